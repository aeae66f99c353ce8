"""The floor of a lockstep round trip: two rclpy processes, the rig's QoS, nothing else.

The pinger publishes a JointState stamped k and waits for the answer carrying the same stamp;
the echo answers each state with a JointState of that stamp (as the controller answers the
plant). Both use the rig's QoS (reliable publishers, best-effort subscribers) and one of two
loop styles:

* ``executor``: a SingleThreadedExecutor, one ``spin_once`` per message (rclpy's usual way);
* ``waitset``: the rig's way (``StreamLoop``): one wait set built once, the stream's
  messages taken directly, no executor pass per message.

    python bench/pingpong.py [--style executor|waitset|both] [--seconds S]

Prints round trips per second. ``measure()`` is what the rig's benchmarks call, so the floor
and the rig are measured in the same run.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
STYLES = ('executor', 'waitset')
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

    return node.create_subscription(JointState, topic, callback, messages.SENSOR_QOS)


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

    def state_callback(message):
        stamp_ns, _, _, _ = messages.joint_state_values(message)
        publisher.publish(messages.command_message(stamp_ns, 2.5))

    spin_once = _spinner(node, style, _subscribe(node, PING, state_callback, style))
    print('echo up', flush=True)
    while not stop_requested():
        spin_once(POLL_PERIOD)
    node.destroy_node()
    return 0


def ping(style: str, seconds: float) -> float:
    """Round trips per second over ``seconds`` (after a warm-up), in this process."""
    from sensor_msgs.msg import JointState

    from pneu_contract import messages

    node = _node('pingpong_ping')
    publisher = node.create_publisher(JointState, PING, messages.STREAM_QOS)
    answered = [-1]

    def answer_callback(message):
        answered[0] = messages.command_values(message)[0]

    spin_once = _spinner(node, style, _subscribe(node, PONG, answer_callback, style))
    deadline = time.monotonic() + 30.0
    while publisher.get_subscription_count() == 0 and time.monotonic() < deadline:
        spin_once(0.05)
    stamp = 0
    count, started = 0, None
    warm_up = time.monotonic() + 1.0
    end = None
    sent = time.monotonic()
    while True:
        now = time.monotonic()
        if started is None and now >= warm_up:
            started, count, end = now, 0, now + seconds
        if end is not None and now >= end:
            break
        if answered[0] == stamp or now - sent > 0.05:  # answered (or lost: send again)
            if answered[0] == stamp:
                stamp += 1_000_000
                count += 1
            state, _, _ = messages.state_messages(stamp, 0.0, 0.0, 1e5, 1e5, 0.0)
            publisher.publish(state)
            sent = now
        spin_once(0.05)
    rate = count / (time.monotonic() - started)
    node.destroy_node()
    return rate


def measure(style: str, seconds: float = 5.0) -> float:
    """Round trips per second of a fresh pinger/echo pair of processes."""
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
        return float(result.stdout.split()[-1])
    finally:
        echo_process.send_signal(2)
        echo_process.wait(10)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--style', default='both', choices=(*STYLES, 'both'))
    parser.add_argument('--seconds', type=float, default=5.0)
    parser.add_argument('--echo', action='store_true', help='(internal) be the echo process')
    parser.add_argument('--quiet', action='store_true', help='(internal) print the rate only')
    options = parser.parse_args(argv)
    if options.echo:
        return echo(options.style)
    if options.quiet:
        print(ping(options.style, options.seconds))
        return 0
    for style in STYLES if options.style == 'both' else (options.style,):
        print(f'ping-pong ({style}): {measure(style, options.seconds):.0f} round trips/s '
              f'(load {os.getloadavg()[0]:.2f})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
