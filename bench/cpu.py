"""CPU time of the graph's processes, from /proc, over the plant's /diagnostics periods.

Each time the plant's periodic status arrives, ``Diagnostics`` (bench_lockstep.py) samples the
CPU time of the processes registered in its ``pids`` (plant, controller, experiment); the CPU a
process spent over a period, divided by the states the plant published in it, is its CPU per
tick. Only periods in which the plant ticked throughout count (active at both ends, at least
``MIN_TICKS`` states): a trial's set-up and judging between trials are not ticks.
"""

from __future__ import annotations

import os
import statistics

MIN_TICKS = 900  # states in a 1 s period: the plant ticked throughout
_TICKS_PER_SECOND = os.sysconf('SC_CLK_TCK')


def process_cpu(pid: int) -> float:
    """CPU time [s] (user + system, all threads) of process ``pid``; NaN once it is gone."""
    try:
        with open(f'/proc/{pid}/stat') as stat:
            fields = stat.read().rsplit(')', 1)[1].split()
    except OSError:
        return float('nan')
    return (int(fields[11]) + int(fields[12])) / _TICKS_PER_SECOND  # utime, stime


def steal() -> float:
    """The machine's steal time so far [s], all cores (/proc/stat: time the hypervisor ran
    something else while a virtual core of ours wanted to run; it stalls even a SCHED_FIFO
    loop, and nothing inside the machine can prevent it)."""
    with open('/proc/stat') as stat:
        fields = stat.readline().split()  # cpu user nice system idle iowait irq softirq steal
    return int(fields[8]) / _TICKS_PER_SECOND


def scheduling_policy(pid: int) -> str:
    """'SCHED_FIFO', 'SCHED_OTHER', ... of process ``pid`` ('gone' once it is gone)."""
    try:
        with open(f'/proc/{pid}/stat') as stat:
            policy = int(stat.read().rsplit(')', 1)[1].split()[38])
    except OSError:
        return 'gone'
    return {0: 'SCHED_OTHER', 1: 'SCHED_FIFO', 2: 'SCHED_RR', 3: 'SCHED_BATCH',
            5: 'SCHED_IDLE'}.get(policy, str(policy))


def cpu_per_tick(statuses, late=('experiment',)) -> dict:
    """Each sampled process's CPU time per tick [us] over the ticking periods of ``statuses``
    (the plant's periodic statuses, each with its CPU sample as the fifth item). A process
    counts the ticks of the periods it was sampled at both ends of only: one started later or
    gone earlier (the experiment) is not diluted by periods it was not there for. A process of
    ``late`` (the experiment: started while the plant ticks, which it then holds to set up its
    first trial) counts from the first period after it was sampled in which the plant did not
    tick throughout: its imports and start-up (a second or two of CPU) are not ticks.

    Returns
    -------
    dict
        role -> CPU per tick [us], and ``'total'`` (their sum; NaN when a ``late`` process was
        sampled but no period of its own was found); empty without a ticking period.
    """
    cpu, ticks, started, sampled = {}, {}, set(), set()
    for before, after in zip(statuses, statuses[1:], strict=False):
        published = int(float(after[3].get('states published', 0)))
        ticking = (published >= MIN_TICKS and before[3].get('lifecycle state') == 'active'
                   and after[3].get('lifecycle state') == 'active')
        for role in after[4]:
            spent = after[4][role] - before[4].get(role, float('nan'))
            if spent != spent:  # NaN: not sampled at both ends, or gone
                continue
            sampled.add(role)
            if role in late and role not in started:
                if not ticking:
                    started.add(role)  # its first hold of the plant: from here on
                continue
            if ticking:
                cpu[role] = cpu.get(role, 0.0) + spent
                ticks[role] = ticks.get(role, 0) + published
    if not ticks:
        return {}
    result = {role: seconds / ticks[role] * 1e6 for role, seconds in cpu.items()}
    result.update((role, float('nan')) for role in sampled - set(result))
    result['total'] = sum(result.values())
    return result


def reported(statuses, key: str = 'cpu per tick [us]') -> float:
    """The median of a node's own ``cpu per tick [us]`` over its statuses (NaN if none)."""
    values = [float(s[3][key]) for s in statuses if key in s[3]]
    return statistics.median(values) if values else float('nan')
