"""The floor of a lockstep round trip: two rclpy processes, the rig's QoS, nothing else.

The pinger publishes a JointState stamped k and waits for the answer carrying the same stamp;
the echo answers each state with a JointState of that stamp (as the controller answers the
plant). Both use the rig's QoS (reliable publishers, best-effort subscribers) and one of three
styles:

* ``executor``: a SingleThreadedExecutor, one ``spin_once`` per message (rclpy's usual way),
  message objects;
* ``waitset``: the rig's loop (``StreamLoop``): one wait set built once, the stream's
  messages taken directly, no executor pass per message; message objects;
* ``raw``: the same loop with raw CDR (``pneu_contract.cdr``: bytes from a template, raw
  takes read at fixed offsets), as the rig's nodes run now.

    python bench/pingpong.py [--style executor|waitset|raw|all] [--seconds S]

Prints round trips per second and the pinger's CPU time per round trip (one side: it publishes
one message and takes one, as the echo does). ``measure()`` is what the rig's benchmarks call,
so the floor and the rig are measured in the same run.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
STYLES = ('executor', 'waitset', 'raw')
PING, PONG = 'pingpong/ping', 'pingpong/pong'


def _node(name):
    import rclpy

    from pneu_runtime.program import init, settle_memory

    init(['--ros-args', '-r', f'__node:={name}'])
    node = rclpy.create_node(name)
    settle_memory()
    return node


def _subscribe(node, topic, callback, style):
    from sensor_msgs.msg import JointState

    from pneu_contract import messages

    return node.create_subscription(JointState, topic, callback, messages.SENSOR_QOS,
                                    raw=style == 'raw')


def _spinner(node, style, subscription):
    """A function that waits at most ``timeout`` [s] and handles what came."""
    from rclpy.executors import SingleThreadedExecutor

    if style == 'executor':
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        return lambda timeout: executor.spin_once(timeout_sec=timeout)
    from pneu_runtime.loop import StreamLoop

    loop = StreamLoop(node, [subscription])
    return loop.spin_once


def echo(style: str) -> int:
    """Answer every state on PING with the same stamp on PONG until stopped."""
    from sensor_msgs.msg import JointState

    from pneu_contract import messages
    from pneu_runtime.program import POLL_PERIOD, stop_requested

    node = _node('pingpong_echo')
    publisher = node.create_publisher(JointState, PONG, messages.STREAM_QOS)

    from pneu_contract import cdr

    def state_callback(message):
        if style == 'raw':
            publisher.publish(cdr.COMMAND.pack(cdr.state_values(message)[0], 2.5))
            return
        stamp_ns, _, _, _ = messages.joint_state_values(message)
        publisher.publish(messages.command_message(stamp_ns, 2.5))

    spin_once = _spinner(node, style, _subscribe(node, PING, state_callback, style))
    print('echo up', flush=True)
    while not stop_requested():
        spin_once(POLL_PERIOD)
    node.destroy_node()
    return 0


def ping(style: str, seconds: float) -> tuple[float, float]:
    """(round trips per second, this process's CPU time per round trip [us]) over ``seconds``
    (after a warm-up)."""
    from sensor_msgs.msg import JointState

    from pneu_contract import cdr, messages

    node = _node('pingpong_ping')
    publisher = node.create_publisher(JointState, PING, messages.STREAM_QOS)
    answered = [-1]

    def answer_callback(message):
        answered[0] = (cdr.command_values(message) if style == 'raw'
                       else messages.command_values(message))[0]

    spin_once = _spinner(node, style, _subscribe(node, PONG, answer_callback, style))
    deadline = time.monotonic() + 30.0
    while publisher.get_subscription_count() == 0 and time.monotonic() < deadline:
        spin_once(0.05)
    stamp = 0
    count, started, cpu_started = 0, None, None
    warm_up = time.monotonic() + 1.0
    end = None
    sent = time.monotonic()
    while True:
        now = time.monotonic()
        if started is None and now >= warm_up:
            started, count, end = now, 0, now + seconds
            cpu_started = time.process_time()
        if end is not None and now >= end:
            break
        if answered[0] == stamp or now - sent > 0.05:  # answered (or lost: send again)
            if answered[0] == stamp:
                stamp += 1_000_000
                count += 1
            if style == 'raw':
                publisher.publish(cdr.STATE.pack(stamp, 0.0, 0.0, 0.0))
            else:
                publisher.publish(messages.state_messages(stamp, 0.0, 0.0, 1e5, 1e5, 0.0)[0])
            sent = now
        spin_once(0.05)
    rate = count / (time.monotonic() - started)
    cpu = (time.process_time() - cpu_started) / max(count, 1) * 1e6
    node.destroy_node()
    return rate, cpu


def measure(style: str, seconds: float = 5.0) -> tuple[float, float]:
    """(round trips per second, CPU time per round trip of one side [us]) of a fresh
    pinger/echo pair of processes."""
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join([str(ROOT / 'src' / 'pneu_contract'),
                                         env.get('PYTHONPATH', '')])
    command = [sys.executable, __file__, '--style', style]
    echo_process = subprocess.Popen([*command, '--echo'], stdout=subprocess.PIPE, text=True,
                                    env=env, start_new_session=True)
    try:
        echo_process.stdout.readline()
        result = subprocess.run([*command, '--seconds', str(seconds), '--quiet'],
                                capture_output=True, text=True, env=env, timeout=seconds + 60)
        if result.returncode != 0:
            raise RuntimeError(f'pinger failed: {result.stderr}')
        rate, cpu = result.stdout.split()[-2:]
        return float(rate), float(cpu)
    finally:
        echo_process.send_signal(2)
        echo_process.wait(10)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--style', default='all', choices=(*STYLES, 'all'))
    parser.add_argument('--seconds', type=float, default=5.0)
    parser.add_argument('--echo', action='store_true', help='(internal) be the echo process')
    parser.add_argument('--quiet', action='store_true', help='(internal) print the rate only')
    options = parser.parse_args(argv)
    if options.echo:
        return echo(options.style)
    if options.quiet:
        print(*ping(options.style, options.seconds))
        return 0
    for style in STYLES if options.style == 'all' else (options.style,):
        rate, cpu = measure(style, options.seconds)
        print(f'ping-pong ({style}): {rate:.0f} round trips/s, {cpu:.0f} us CPU per round trip '
              f'one side (load {os.getloadavg()[0]:.2f})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
