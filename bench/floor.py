"""The floor of the rig's topology: its 1 kHz message pattern with no work at all.

    python bench/floor.py [--seconds S] [--rounds N] [--forms abcde] [--normal-priority]

The rig's processes stripped to their messages: rclpy, raw CDR from the contract's templates
(``pneu_contract.cdr``: the graph's bytes), the nodes' QoS and loops (``StreamLoop``):

* plant: every 1 ms on absolute deadlines the state and both pressures (``StatePublishers``),
  ticked by the plant's own loop (``pneu_plant.plant_node.spin_once``); of the states due in
  the measured window it counts those answered and each answer's latency (receipt minus the
  tick's deadline, as the plant's loop latency);
* controller: waits on the state (depth 1), answers each with a command of its stamp;
* recorder: drains the four streams every ``recorder.BATCH_PERIOD`` (20 ms), best effort with
  deep queues (the realtime recorder's QoS), and counts them.

What is left: the middleware, the loops, the wake-ups. Forms (interleaved rounds, after the raw
ping-pong of the same run): ``a`` three processes, as the graph, on the environment's
transports (by default UDP and shared memory); ``b`` plant and controller composed in one
process (two nodes, one loop, as ``pneu_bringup.emulated_rig``: Fast DDS delivers within the
process, in the publishing call, so the plant's take after each publish answers the state),
the recorder apart; ``c`` form a over UDP only (``FASTDDS_BUILTIN_TRANSPORTS=UDPv4`` with the
``SUBNET`` range and the static peer 127.0.0.1: on ``LOCALHOST`` rmw_fastrtps adds shared
memory whatever the variable says, docs/testing.md); ``d`` plant and controller alone; ``e``
form a with a plant that wakes once a tick: it sleeps to the deadline, takes the commands that
came (a pass with a zero timeout) and publishes; its latency is then the middleware's receipt
of the command (``received_timestamp``) minus the tick's deadline (the loop meets the command
at the next tick, where a plant applies it anyway).

Plant and controller run under SCHED_FIFO 10 (``apply_scheduling``, as bench/bench_realtime.py
starts them; ``--normal-priority``: not), the recorder at normal priority (as the experiment).
Each process's CPU time (all threads; bench/cpu.py) and its threads' voluntary context
switches (wake-ups) come from /proc at the start and the end of the window, per plant tick in
it; shared memory was in use if a process has Fast DDS's ``dds.shm`` threads. The total of form
a is the floor of the graph's topology on this machine, against issue 21's 0.45 ms target.
"""

from __future__ import annotations

import argparse
import functools
import json
import operator
import os
import select
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_lockstep import COMPOSED, UDP_ONLY, load, own_domain  # noqa: E402
from bench_realtime import CONTROLLER_CPU_RATIO, TOTAL_CPU_TARGET  # noqa: E402
from cpu import process_cpu, scheduling_policy  # noqa: E402
from sensor_msgs.msg import FluidPressure, JointState  # noqa: E402

from pneu_contract import cdr, messages  # noqa: E402
from pneu_experiment.recorder import BATCH_PERIOD  # noqa: E402
from pneu_plant import plant_node  # noqa: E402
from pneu_plant.loop_quality import StatePublishers  # noqa: E402
from pneu_plant.model import TICK  # noqa: E402
from pneu_runtime.loop import StreamLoop  # noqa: E402

PLANT, CONTROLLER, RECORDER = 'plant', 'controller', 'recorder'
GRAPH = (PLANT, CONTROLLER, RECORDER)
FORMS = {  # form -> (label, processes, environment, the plant wakes once a tick)
    'a': ('three processes, as the graph', GRAPH, {}, False),
    'b': ('plant and controller composed in one process', (COMPOSED, RECORDER), {}, False),
    'c': ('three processes, UDP only', GRAPH, UDP_ONLY, False),
    'd': ('plant + controller alone (no recorder)', (PLANT, CONTROLLER), {}, False),
    'e': ('form a, the plant waking once a tick (latency: at the receipt)', GRAPH, {}, True),
}
SETTLE = 1.5  # [s] from the last process up to the window: discovery, the first ticks
TAIL = 0.3  # [s] the plant ticks on after the window, so the window's last answers come
LINGER = 0.5  # [s] controller and recorder stay after the plant's end
START_TIMEOUT = 60.0  # [s] for a process to import, make its nodes and say so
IDLE_VOLTAGE = 2.5  # [V] the controller's answer: any command will do, the floor does no work
STREAMS = 4  # the recorder's streams: state, both pressures, command


class _Plant:
    """The plant's messages and loop without its physics, on ``node``: the attributes and
    ``realtime_step`` that ``pneu_plant.plant_node.spin_once`` drives. ``wake_once``: the
    latency from the middleware's receipt (the loop takes the commands at deadlines)."""

    clock_mode = 'realtime'
    active = True

    def __init__(self, node, wake_once: bool = False):
        self.node = node
        self.streams = StatePublishers(node, clock=False)
        self.subscription = node.create_subscription(
            JointState, messages.COMMAND_TOPIC, self.command_callback, messages.SENSOR_QOS,
            raw=True)
        # [s] system clock minus monotonic, for the receipts (None: latency at the callback)
        self._to_system = time.time() - time.monotonic() if wake_once else None
        self.tick_count, self.last_answered_ns = 0, -1
        self.wall_start = None  # [s] monotonic at plant time 0
        self.window = (float('inf'), float('inf'))  # [s] monotonic: the measured ticks' deadlines
        self.ticks, self.skipped = 0, 0
        self.latencies = []  # [s] of the window's answered states
        self._waiting = {}  # stamp [ns] -> deadline [s] of the window's states not answered yet

    def realtime_step(self, now: float, after_tick=lambda: None) -> float:
        """Publish the ticks due at wall time ``now`` [s] (as the plant: a stall of more than
        ``MAX_CATCH_UP_TICKS`` is skipped, ``after_tick`` is called after each publish); return
        the next deadline [s]."""
        if self.wall_start is None:
            self.wall_start = now - self.tick_count * TICK
        due = int((now - self.wall_start) / TICK) - self.tick_count
        if due > plant_node.MAX_CATCH_UP_TICKS:
            self.skipped += due - 1
            self.wall_start = now - (self.tick_count + 1) * TICK
            due = 1
        for _ in range(max(due, 0)):
            self.tick_count += 1
            stamp_ns = self.tick_count * plant_node.TICK_NS
            deadline = self.wall_start + self.tick_count * TICK
            if self.window[0] <= deadline < self.window[1]:
                self._waiting[stamp_ns] = deadline
                self.ticks += 1
            self.streams.publish(stamp_ns, 0.0, 0.0, 1e5, 1e5, 0.0)
            after_tick()
        return self.wall_start + (self.tick_count + 1) * TICK

    def command_callback(self, data: bytes, info: dict) -> None:
        now = time.monotonic()
        answered_ns = cdr.command_values(data)[0]
        self.last_answered_ns = max(self.last_answered_ns, answered_ns)
        deadline = self._waiting.pop(answered_ns, None)
        if deadline is None:
            return
        if self._to_system is not None:
            now = info['received_timestamp'] * 1e-9 - self._to_system
        self.latencies.append(now - deadline)

    def report(self) -> dict:
        """``ticks`` (deadlines in the window), ``answered`` (of them), ``latency_p99_ms``
        (the plant's p99: ordered[int(0.99 (n - 1))]; NaN without an answer), ``skipped``."""
        ordered = sorted(self.latencies)
        p99 = ordered[int(0.99 * (len(ordered) - 1))] * 1e3 if ordered else float('nan')
        return {'ticks': self.ticks, 'answered': len(ordered), 'latency_p99_ms': p99,
                'skipped': self.skipped}


class _Controller:
    """The controller's messages, on ``node``: each state answered by a command of its stamp."""

    def __init__(self, node):
        self.node = node
        self.publisher = node.create_publisher(JointState, messages.COMMAND_TOPIC,
                                               messages.STREAM_QOS)
        self.subscription = node.create_subscription(
            JointState, messages.STATE_TOPIC, self.state_callback, messages.LATEST_QOS, raw=True)

    def state_callback(self, data: bytes) -> None:
        self.publisher.publish(cdr.COMMAND.pack(cdr.state_values(data)[0], IDLE_VOLTAGE))

    def report(self) -> dict:
        return {}


class _Recorder:
    """The realtime recorder's messages on ``node``: four streams drained every BATCH_PERIOD."""

    def __init__(self, node):
        self.node = node
        self.loop = StreamLoop(node)
        self.loop.batch_period = BATCH_PERIOD
        self.window = (float('inf'), float('inf'))  # [s] monotonic
        self.taken = 0  # messages taken in the window
        qos = messages.recording_qos([messages.STREAM_QOS])
        topics = [(messages.STATE_TOPIC, JointState), (messages.COMMAND_TOPIC, JointState),
                  *((topic, FluidPressure) for topic in messages.PRESSURE_TOPICS)]
        for topic, message_type in topics:
            self.loop.add_stream(node.create_subscription(
                message_type, topic, lambda data, info: self.keep([(data, info)]), qos,
                raw=True), self.keep)

    def keep(self, taken: list) -> None:
        self.taken += len(taken) if self.window[0] <= time.monotonic() < self.window[1] else 0

    def report(self) -> dict:
        return {'taken': self.taken}


def _loop(parts: dict):
    """(StreamLoop, plant or None) of a process's parts: the plant's loop waits on its
    commands and, composed, on the controller's states too."""
    if RECORDER in parts:
        return parts[RECORDER].loop, None
    # Composed, as pneu_bringup.emulated_rig: one loop for both nodes, the controller's states
    # first, so the plant's take after its publish (StreamLoop.take_local) meets the state,
    # answers it, and meets the answer, in one pass.
    ordered = sorted(parts.values(), key=lambda part: part is parts.get(PLANT))
    nodes = [part.node for part in ordered]
    return (StreamLoop(nodes[0], [part.subscription for part in ordered], others=nodes[1:]),
            parts.get(PLANT))


def _run_plant(plant: _Plant, loop, stop: float, wake_once: bool) -> None:
    """The plant's realtime loop until ``stop`` (time.monotonic [s]); ``wake_once``: sleep to
    each deadline, take what came without waiting, tick."""
    deadline = time.monotonic()
    while time.monotonic() < stop:
        if wake_once:
            time.sleep(max(deadline - time.monotonic(), 0.0))
            loop.spin_once(0.0)
            deadline = plant.realtime_step(time.monotonic())
        else:
            deadline = plant_node.spin_once(plant, loop, deadline)


def run_role(role: str, priority: int, wake_once: bool = False) -> int:
    """One process of a form: make ``role``'s nodes ('plant', 'controller', 'recorder' or
    'plant+controller'; ``wake_once``: see form e), say ``ready``, read the window's start and
    end (time.monotonic [s]) from stdin, run until after its end, print the parts' reports as
    one JSON line."""
    import rclpy

    from pneu_runtime.program import POLL_PERIOD, init, settle_memory
    from pneu_runtime.scheduling import apply_scheduling

    init([])
    kinds = {PLANT: lambda node: _Plant(node, wake_once), CONTROLLER: _Controller,
             RECORDER: _Recorder}
    parts = {part: kinds[part](rclpy.create_node(f'floor_{part}')) for part in role.split('+')}
    loop, plant = _loop(parts)
    settle_memory()
    apply_scheduling(next(iter(parts.values())).node, priority)  # (0: leaves it)
    print('ready', flush=True)
    start, end = (float(value) for value in sys.stdin.readline().split())
    for part in parts.values():
        part.window = (start, end)
    stop = end + TAIL + (0.0 if plant else LINGER)
    if plant is not None:
        _run_plant(plant, loop, stop, wake_once)
    else:
        while time.monotonic() < stop:
            loop.spin_once(POLL_PERIOD)
    report = {name: part.report() for name, part in parts.items()}
    for part in parts.values():
        part.node.destroy_node()
    rclpy.try_shutdown()
    print(json.dumps(report), flush=True)
    return 0


def _sample(pid: int) -> tuple[float, int, bool]:
    """(CPU time [s], voluntary context switches of all threads, a Fast DDS shared-memory
    thread is there) of process ``pid``, now."""
    shm, switches = False, 0
    for task in Path(f'/proc/{pid}/task').glob('*'):
        try:
            shm = shm or (task / 'comm').read_text().startswith('dds.shm')
            status = (task / 'status').read_text()
        except OSError:  # a thread that ended
            continue
        switches += int(status.split('voluntary_ctxt_switches:')[1].split()[0])
    return process_cpu(pid), switches, shm


def _sleep_until(when: float) -> None:
    time.sleep(max(when - time.monotonic(), 0.0))


def run_form(form: str, seconds: float, priority: int) -> dict:
    """Run one form (a key of ``FORMS``) for ``seconds`` [s] of measured window.

    Returns
    -------
    dict
        ``label``, ``shm`` (True if a process used shared memory), ``policies`` {process:
        scheduling policy}, ``cpu`` {process: CPU per tick [us], ``total``}, ``wakeups``
        {process: voluntary context switches of its threads per tick, ``total``}, ``ticks``,
        ``answered`` (fraction of the window's states [1]), ``latency_p99_ms`` [ms],
        ``skipped`` (ticks), ``recorded`` (messages taken per stream and tick [1], to a batch
        at the window's edges; None without a recorder).
    """
    _, roles, environment, wake_once = FORMS[form]
    env = {**os.environ, **environment}
    log = Path(tempfile.mkstemp(prefix=f'bench_floor_{form}_', suffix='.log')[1])
    processes = {}
    with log.open('a') as log_file:
        try:
            for role in roles:
                processes[role] = subprocess.Popen(
                    [sys.executable, __file__, '--role', role, '--priority',
                     str(0 if role == RECORDER else priority),
                     *(['--wake-once'] if wake_once else [])],
                    stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=log_file, text=True,
                    env=env, start_new_session=True)
            for role, process in processes.items():
                if (not select.select([process.stdout], [], [], START_TIMEOUT)[0]
                        or process.stdout.readline().strip() != 'ready'):
                    raise RuntimeError(f'floor: the {role} process did not start: '
                                       f'{log.read_text()[-600:]}')
            start = time.monotonic() + SETTLE
            end = start + seconds
            for process in processes.values():
                process.stdin.write(f'{start!r} {end!r}\n')
                process.stdin.flush()
            _sleep_until(start)
            before = {role: _sample(p.pid) for role, p in processes.items()}
            policies = {role: scheduling_policy(p.pid) for role, p in processes.items()}
            _sleep_until(end)
            after = {role: _sample(p.pid) for role, p in processes.items()}
            reports = {}
            for role, process in processes.items():
                out, _ = process.communicate(timeout=30)
                if process.returncode != 0:
                    raise RuntimeError(f'floor: the {role} process failed '
                                       f'({process.returncode}): {log.read_text()[-600:]}')
                reports.update(json.loads(out.strip().splitlines()[-1]))
        finally:
            for process in processes.values():
                if process.poll() is None:
                    process.kill()
                    process.wait(10)
    log.unlink()
    return _form_figures(form, before, after, reports, policies)


def _form_figures(form, before, after, reports, policies) -> dict:
    plant = reports[PLANT]
    ticks = max(plant['ticks'], 1)
    cpu = {role: (after[role][0] - before[role][0]) / ticks * 1e6 for role in before}
    wakeups = {role: (after[role][1] - before[role][1]) / ticks for role in before}
    cpu['total'], wakeups['total'] = sum(cpu.values()), sum(wakeups.values())
    recorder = reports.get(RECORDER)
    return {'label': FORMS[form][0], 'shm': any(sample[2] for sample in before.values()),
            'policies': policies, 'cpu': cpu, 'wakeups': wakeups, 'ticks': plant['ticks'],
            'answered': plant['answered'] / ticks, 'latency_p99_ms': plant['latency_p99_ms'],
            'skipped': plant['skipped'],
            'recorded': recorder['taken'] / (STREAMS * ticks) if recorder else None}


def _mean(runs: list, *keys) -> float:
    values = [functools.reduce(operator.getitem, keys, run) for run in runs]
    return sum(values) / len(values)


def _combined(runs: list) -> dict:
    """One form's rounds (``run_form``'s dicts) as one: the means of CPU, wake-ups, answered
    and recorded, the worst p99 latency, the sums of ticks and skipped ticks, and
    ``total_range`` (the least and the most total CPU per tick of a round [us])."""
    first = runs[0]
    totals = [run['cpu']['total'] for run in runs]
    return {**first, 'cpu': {role: _mean(runs, 'cpu', role) for role in first['cpu']},
            'wakeups': {role: _mean(runs, 'wakeups', role) for role in first['wakeups']},
            'answered': _mean(runs, 'answered'), 'total_range': (min(totals), max(totals)),
            'latency_p99_ms': max(run['latency_p99_ms'] for run in runs),
            'recorded': None if first['recorded'] is None else _mean(runs, 'recorded'),
            'ticks': sum(run['ticks'] for run in runs), 'shm': any(run['shm'] for run in runs),
            'skipped': sum(run['skipped'] for run in runs)}


def measure(seconds: float = 3.0, forms: str = 'abcde', priority: int = 10,
            rounds: int = 2) -> dict:
    """The raw ping-pong, then ``rounds`` rounds of the forms, each form ``seconds`` measured.

    Parameters
    ----------
    seconds : float
        Measured window of each form in each round [s] (a form also takes 4-6 s to start,
        settle and stop).
    forms : str
        Keys of ``FORMS``, in the order they run in each round.
    priority : int
        SCHED_FIFO priority of plant and controller (0: normal priority).
    rounds : int
        How often each form runs (the rounds interleave, so a change of the machine's load
        falls on every form alike).

    Returns
    -------
    dict
        ``seconds`` [s], ``priority``, ``rounds``, ``load_before`` and ``load_after`` (load
        averages, 1/5/15 min, as text), ``pingpong_raw`` ((round trips/s, CPU per round trip of
        one side [us]) of ``pingpong.measure('raw')`` in this run), ``target_us`` (the total
        CPU per tick target [us]) and ``forms`` {form: ``run_form``'s dict over the rounds:
        means, the worst p99 latency, and ``total_range`` (least, most total CPU per tick of a
        round [us]))}.
    """
    from pingpong import measure as pingpong

    own_domain()
    figures = {'seconds': seconds, 'priority': priority, 'rounds': rounds, 'load_before': load(),
               'pingpong_raw': pingpong('raw'), 'target_us': TOTAL_CPU_TARGET}
    runs = {form: [] for form in forms}
    for _ in range(rounds):
        for form in forms:
            runs[form].append(run_form(form, seconds, priority))
    figures['forms'] = {form: _combined(form_runs) for form, form_runs in runs.items()}
    figures['load_after'] = load()
    return figures


def _us(cpu: dict, role: str) -> str:
    return f'{cpu[role]:.0f}' if role in cpu else '-'


def _span(row: dict) -> str:
    low, high = row['total_range']
    return f'{row["cpu"]["total"]:.0f} ({low:.0f}-{high:.0f})'


def _lever(forms: dict, form: str, what: str) -> list[str]:
    if form not in forms or 'a' not in forms:
        return []
    ours, theirs = forms[form]['cpu']['total'], forms['a']['cpu']['total']
    return [f'- {what} ({form}): {ours - theirs:+.0f} us per tick ({100 * (ours / theirs - 1):+.0f}'
            f' %) against form a (rounds: {_span(forms[form])} against {_span(forms["a"])}).']


def lines(figures: dict) -> list[str]:
    """The figures of ``measure`` as markdown lines.

    Parameters
    ----------
    figures : dict
        ``measure``'s result.

    Returns
    -------
    list of str
        The conditions and the raw ping-pong, a table of the forms (CPU per tick of each
        process and in total [us], wake-ups, answered, p99 latency, recorded, shared memory),
        then the floor against the target and what each lever changes.
    """
    rate, side = figures['pingpong_raw']
    forms = figures['forms']
    asked = f'SCHED_FIFO {figures["priority"]}' if figures['priority'] else 'normal priority'
    ran = sorted({policy for row in forms.values()
                  for role, policy in row['policies'].items() if role != RECORDER})
    found = [f'The rig\'s 1 kHz message pattern with no work at all (bench/floor.py: raw CDR, the '
             f'nodes\' QoS and loops; plant and controller asked for {asked} and ran '
             f'{", ".join(ran)}, the recorder at normal priority; {figures["rounds"]} interleaved '
             f'rounds of {figures["seconds"]:g} s per form; load {figures["load_before"]} before, '
             f'{figures["load_after"]} after). Raw ping-pong of this run: {rate:.0f} round '
             f'trips/s, {side:.0f} us CPU per side. CPU per tick [us] (the mean of the rounds; '
             'the total\'s least and most in brackets) and wake-ups per tick (voluntary context '
             'switches of all threads), from /proc:', '',
             '| form | plant | controller | plant + controller | recorder | total | total / raw '
             'ping-pong side | wake-ups per process (total) | answered | p99 latency | recorded '
             '| shared memory |', '|' + ' --- |' * 12]
    for form, row in forms.items():
        cpu = row['cpu']
        recorded = '-' if row['recorded'] is None else f'{100 * row["recorded"]:.1f} %'
        wakeups = ' / '.join(f'{value:.1f}' for role, value in row['wakeups'].items()
                             if role != 'total') + f' ({row["wakeups"]["total"]:.1f})'
        found.append(f'| {form}: {row["label"]} | {_us(cpu, PLANT)} | {_us(cpu, CONTROLLER)} '
                     f'| {_us(cpu, COMPOSED)} | {_us(cpu, RECORDER)} | {_span(row)} '
                     f'| {cpu["total"] / side:.2f} | {wakeups} | {100 * row["answered"]:.2f} % '
                     f'| {row["latency_p99_ms"]:.3f} ms | {recorded} '
                     f'| {"yes" if row["shm"] else "no"} |')
    found.append('')
    if 'a' in forms:
        floor, target = forms['a']['cpu']['total'], figures['target_us']
        verdict = (f'above the {target:.0f} us target: the target is out of reach for this '
                   'topology on this machine, whatever work the nodes do' if floor > target
                   else f'within the {target:.0f} us target')
        found.append(f'- The floor of the graph\'s topology (form a): {floor:.0f} us of CPU per '
                     f'tick with no work at all, {verdict}.')
        controller = forms['a']['cpu'][CONTROLLER] / side
        found.append(
            f'- The controller in a process of its own (form a, a physical rig\'s topology): '
            f'{controller:.2f} x the raw ping-pong\'s CPU per side with no work at all, '
            + (f'above the {CONTROLLER_CPU_RATIO} x target: out of reach in a process of its '
               'own on this machine, whatever it computes' if controller > CONTROLLER_CPU_RATIO
               else f'within the {CONTROLLER_CPU_RATIO} x target') + '.')
    if 'b' in forms:
        floor, target = forms['b']['cpu']['total'], figures['target_us']
        found.append(f'- The floor of the graph as the launch file starts the emulator (form b): '
                     f'{floor:.0f} us of CPU per tick with no work at all, ' + (
                         f'leaving {target - floor:.0f} us of the {target:.0f} us target for all '
                         'the work of the three nodes.' if floor < target else
                         f'above the {target:.0f} us target: out of reach in this run.'))
    return found + [*_lever(forms, 'b', 'Plant and controller composed in one process'),
                    *_lever(forms, 'c', 'UDP only'), *_lever(forms, 'd', 'Without the recorder'),
                    *_lever(forms, 'e', 'The plant waking once a tick')]


def _bad(name: str, value, allowed: str) -> None:
    from pneu_runtime.status import ExitStatus

    print(f'--{name} = {value}: must be {allowed}', file=sys.stderr)
    raise SystemExit(ExitStatus.USAGE)


def main(argv=None) -> list[str]:
    """Measure and print; returns the markdown lines (bench/run_all.py's use)."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--seconds', type=float, default=3.0, help='measured per form and round')
    parser.add_argument('--rounds', type=int, default=2, help='rounds of the forms')
    parser.add_argument('--forms', default='abcde', help='which forms, in order')
    parser.add_argument('--normal-priority', action='store_true')
    parser.add_argument('--role', help=argparse.SUPPRESS)
    parser.add_argument('--priority', type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument('--wake-once', action='store_true', help=argparse.SUPPRESS)
    options = parser.parse_args(argv)
    if options.role:
        raise SystemExit(run_role(options.role, options.priority, options.wake_once))
    if not 1.0 <= options.seconds <= 60.0:
        _bad('seconds', f'{options.seconds:g}', '1-60 s')
    if not 1 <= options.rounds <= 10:
        _bad('rounds', options.rounds, '1-10')
    if not options.forms or set(options.forms) - set(FORMS):
        _bad('forms', repr(options.forms), f'letters of {"".join(FORMS)}')
    result = lines(measure(options.seconds, options.forms,
                           0 if options.normal_priority else 10, options.rounds))
    print('\n'.join(result))
    return result


if __name__ == '__main__':
    main()
