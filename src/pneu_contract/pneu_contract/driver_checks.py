"""The judgements of ``check_driver``, ROS-free: functions over arrays of what a driver published
(stamps, positions, pressures), each returning a ``Check`` (name, verdict, detail).

Thresholds and why (the defaults of ``check_driver``):

* State rate: ``1 / sample period`` within ``RATE_TOLERANCE`` (5 %) of the contract's 1 kHz;
  the sample period is the median of the stamp differences shorter than 1.5 times their 10th
  percentile, so gaps of lost samples (best effort may drop some) do not count as periods. 5 %
  admits clock drift and rounding, while a 500 Hz driver is off by 50 %.
* Jitter: the 99th percentile of each period's distance from the nearest whole number of nominal
  periods (a lost sample is not jitter) at most ``JITTER_LIMIT`` = half a period: below that every
  sample keeps its own slot on the 1 ms grid and the controller's dt (from the stamps) never falls
  below half the nominal. The emulator's stamps are exact (0 ms); the driver double's sample
  times jitter with 0.1 ms standard deviation, so its periods (a difference of two) have a p99 of
  about 2.58 * 0.14 = 0.37 ms.
* Clock pace: stamps must advance as fast as the wall clock (within 5 %), measured on the lower
  envelope of receipt time - stamp (the fastest deliveries), which a late delivery cannot move.
* Response: a small opening must move the piston by more than ``RESPONSE_TRAVEL`` (1 mm, 50
  times the double's 20 um position noise) or change P1 - P2 by more than
  ``RESPONSE_PRESSURE`` (10 kPa, ten times the double's 1 kPa pressure noise) in the commanded
  direction. A 4 % opening moves the emulator's default piston and the double's a tenth of the
  stroke (20 mm, where the checker stops the probe) in about 0.15 s, with P1 - P2 up by more
  than 100 kPa.
* Fail-safe (realtime): whether the valve was centred is read from the piston's speed. Four drives
  with the same opening end at a stop time t: the valve held on (a reference), centred by a valid
  command ``watchdog_timeout`` after t (a reference), the commands stopped at t, and NaN
  commands from t. Each gives the ratio of the speed in a window that starts
  ``watchdog_timeout + margin`` after t to the speed just before t. A centred valve decelerates
  the piston (closed chambers: an air spring and friction), a held one does not: for a 150 ms
  drive at 2 % opening from rest, a 50 ms timeout and a 100 ms margin the emulator's ratios are
  0.19 centred and 0.85 held, the double's 0.36 and 0.92 (``tests/test_check_driver.py``). A
  fail-safe run passes when its ratio is nearer the centred reference than the held one (below
  their midpoint); a driver that centres 2 ms late scores 0.20 and 0.37, one that centres 25 ms
  late 0.29 and 0.46, one that never does 0.85 and 0.92. The references must be at least
  ``MIN_SEPARATION`` (0.15) apart to judge at all; the same on P1 - P2 when the piston does not
  move. Measured against the driver's own references (the four drives start from the same place,
  the checker brings the piston back), the rule holds for any rig the references can tell apart.
* Fail-safe (lockstep): the plant must not advance without a valid answer.
* Valve range: the driver's declared ``valve_*_voltage`` must equal the checker's, or nothing is
  driven. Undeclared, the checker's centre voltage is sent in pulses of 5, 10 and 20 ms, each
  followed by 150 ms of silence (the driver's watchdog centres the valve after 50 ms): a piston
  that moves more than ``RESPONSE_TRAVEL`` (1 mm, 50 times the double's position noise) means
  that voltage is no centre, and the commands stop there. The exposure is the pulse plus the
  driver's watchdog timeout (it holds the last command that long): 5 V on the double's 0-5 V
  valve at 0.4 MPa is full opening, and a 5 ms pulse moves its piston 57-64 mm (measured),
  where the checker's former 0.3 s "centre" took it 0.18 m into the end stop.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

RATE_TOLERANCE = 0.05  # relative
JITTER_LIMIT = 0.5  # of the nominal period
PACE_TOLERANCE = 0.05  # relative
RESPONSE_TRAVEL = 1e-3  # [m]
RESPONSE_PRESSURE = 10e3  # [Pa]
MIN_SEPARATION = 0.15  # between the held and centred speed ratios
MIN_SPEED = 3e-3  # [m/s] slower than this, motion says nothing (the pressures are used)
MIN_PRESSURE_RATE = 20e3  # [Pa/s] likewise for d(P1 - P2)/dt


@dataclass(frozen=True)
class Check:
    """One row of the report: ``passed`` True, False, or None (information, never a failure)."""

    name: str
    passed: bool | None
    detail: str

    def __post_init__(self):
        if self.passed is not None:  # numpy's bool is not a bool
            object.__setattr__(self, 'passed', bool(self.passed))

    @property
    def label(self) -> str:
        return {True: 'PASS', False: 'FAIL', None: 'info'}[self.passed]


def report(checks) -> str:
    """The checks as a table."""
    width = max(len(c.name) for c in checks)
    lines = [f'{"check":<{width}}  result  detail', f'{"-" * width}  ------  ------']
    lines += [f'{c.name:<{width}}  {c.label:<6}  {c.detail}' for c in checks]
    return '\n'.join(lines)


def failures(checks) -> list[str]:
    """Names of the failed checks."""
    return [c.name for c in checks if c.passed is False]


# -- the stream ----------------------------------------------------------------------------------

def periods(stamps_ns) -> np.ndarray:
    """Differences of consecutive stamps [ns] (int64)."""
    return np.diff(np.asarray(stamps_ns, dtype=np.int64))


def state_rate(stamps_ns, nominal_rate: float, tolerance: float = RATE_TOLERANCE) -> Check:
    """The sample rate (1 / the sample period of the stamps) against ``nominal_rate`` [Hz];
    lost samples (gaps of whole periods) are counted, not failed."""
    steps = periods(stamps_ns)
    steps = steps[steps > 0]
    if steps.size < 10:
        return Check('state rate', False, f'only {steps.size + 1} distinct stamps received')
    median = float(np.median(steps[steps < 1.5 * np.percentile(steps, 10)]))
    rate = 1e9 / median
    expected = (np.asarray(stamps_ns)[-1] - np.asarray(stamps_ns)[0]) / median + 1
    lost = 1.0 - (steps.size + 1) / expected
    detail = (f'{rate:.1f} Hz (median period {median / 1e6:.3f} ms), expected '
              f'{nominal_rate:g} Hz +- {tolerance:.0%}; {max(lost, 0.0):.1%} of samples lost')
    return Check('state rate', abs(rate / nominal_rate - 1.0) <= tolerance, detail)


def jitter(stamps_ns, nominal_rate: float, limit: float = JITTER_LIMIT) -> Check:
    """99th percentile of the period error: each period's distance from the nearest whole number
    (at least one) of nominal periods; at most ``limit`` nominal periods."""
    steps = periods(stamps_ns)
    steps = steps[steps > 0].astype(float)
    if steps.size < 10:
        return Check('jitter', False, 'too few periods to measure')
    nominal = 1e9 / nominal_rate
    slots = np.maximum(np.round(steps / nominal), 1.0)
    p99 = float(np.percentile(np.abs(steps - slots * nominal), 99))
    return Check('jitter', p99 <= limit * nominal,
                 f'p99 period error {p99 / 1e6:.3f} ms, at most {limit * nominal / 1e6:.3f} ms '
                 f'(half a period)')


def monotonic(stamps_ns, repeats_allowed: bool) -> Check:
    """Stamps never go backwards (and, unless ``repeats_allowed``, never repeat)."""
    steps = periods(stamps_ns)
    backwards = int(np.sum(steps < 0))
    repeats = int(np.sum(steps == 0))
    bad = backwards + (0 if repeats_allowed else repeats)
    detail = f'{len(stamps_ns)} states, {backwards} steps backwards, {repeats} repeated stamps'
    if repeats_allowed:
        detail += ' (re-published states)'
    return Check('monotonic stamps', bad == 0, detail)


def clock_pace(stamps_ns, received_s, tolerance: float = PACE_TOLERANCE,
               bins: int = 10) -> Check:
    """The stamps advance at the pace of the wall clock, within ``tolerance`` (a driver whose
    clock runs slow, or that runs slower than real time): the slope of the lower envelope of
    (receipt time - stamp), the fastest delivery of each tenth of the run, against the receipt
    time is 1 - pace."""
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    received = np.asarray(received_s, dtype=float)
    if stamps.size < 10 * bins:
        return Check('clock pace', False, 'too few states to measure')
    delays = received - (stamps - stamps[0]) * 1e-9
    fastest = [part[np.argmin(delays[part])] for part in np.array_split(np.arange(stamps.size),
                                                                      bins)]
    drift = float(np.polyfit(received[fastest], delays[fastest], 1)[0])
    elapsed = received[-1] - received[0]
    pace = 1.0 - drift
    return Check('clock pace', abs(drift) <= tolerance,
                 f'stamps advance {pace:.3f} s per wall-clock second over {elapsed:.1f} s '
                 f'(1 +- {tolerance:g})')


def clock_mode(unanswered_stamps_ns, clock_published: bool) -> str:
    """'lockstep' when the driver, left unanswered, published no new state (re-published the
    same one) or publishes /clock; else 'realtime'."""
    distinct = np.unique(np.asarray(unanswered_stamps_ns, dtype=np.int64)).size
    return 'lockstep' if clock_published or distinct <= 2 else 'realtime'


def shared_stamps(state_stamps_ns, pressure_stamps_ns) -> float:
    """Fraction of the pressure samples whose stamp is a state's stamp."""
    pressure = np.asarray(pressure_stamps_ns, dtype=np.int64)
    if pressure.size == 0:
        return 0.0
    return float(np.mean(np.isin(pressure, np.asarray(state_stamps_ns, dtype=np.int64))))


def diagnostics(statuses, keys) -> Check:
    """The driver's /diagnostics: ``statuses`` (name, level, message, values) received, ``keys``
    the contract's. Other nodes publish /diagnostics too (the controller): a driver's status is
    one with any of the keys; without any such, the last status is judged."""
    if not statuses:
        return Check('diagnostics', False, 'nothing on /diagnostics')
    statuses = [s for s in statuses if any(k in s[3] for k in keys)] or statuses
    name, level, _, values = statuses[-1]
    missing = [k for k in keys if k not in values]
    return Check('diagnostics', not missing,
                 f'{len(statuses)} statuses, last {name!r} ({level})'
                 + (f'; missing keys: {", ".join(missing)}' if missing else
                    ', with the contract keys'))


# -- motion --------------------------------------------------------------------------------------

def window(stamps_ns, values, start_ns: int, end_ns: int) -> tuple[np.ndarray, np.ndarray]:
    """(time [s] from ``start_ns``, values) of the samples stamped in [start_ns, end_ns)."""
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    chosen = (stamps >= start_ns) & (stamps < end_ns)
    values = np.asarray(values, dtype=float)[chosen]
    times = (stamps[chosen] - start_ns) * 1e-9
    finite = np.isfinite(values)
    return times[finite], values[finite]


def rate_of_change(stamps_ns, values, start_ns: int, end_ns: int) -> float:
    """Least-squares slope [unit/s] of ``values`` over [start_ns, end_ns) (NaN if fewer than 5
    samples)."""
    times, values = window(stamps_ns, values, start_ns, end_ns)
    if times.size < 5 or np.ptp(times) <= 0.0:
        return float('nan')
    return float(np.polyfit(times, values, 1)[0])


def mean_over(stamps_ns, values, start_ns: int, end_ns: int) -> float:
    """Mean of ``values`` over [start_ns, end_ns) (NaN if none)."""
    _, values = window(stamps_ns, values, start_ns, end_ns)
    return float(np.mean(values)) if values.size else float('nan')


def response(direction: int, travel: float, pressure_change: float, opening: float,
             min_travel: float = RESPONSE_TRAVEL,
             min_pressure: float = RESPONSE_PRESSURE) -> Check:
    """A small opening toward ``direction`` (+1: chamber 1 to supply) moved the piston by
    ``travel`` [m] and changed P1 - P2 by ``pressure_change`` [Pa] (NaN: no pressures): passed if
    either went the commanded way by more than its threshold."""
    moved = direction * travel
    pressed = direction * pressure_change
    pressures = ('' if np.isnan(pressure_change)
                 else f', P1 - P2 {pressure_change / 1e3:+.1f} kPa')
    detail = (f'{opening:+.1%} opening: piston {travel * 1e3:+.2f} mm{pressures} (needs '
              f'{direction * min_travel * 1e3:+g} mm or {direction * min_pressure / 1e3:+g} kPa)')
    passed = bool(moved > min_travel or (not np.isnan(pressed) and pressed > min_pressure))
    if not passed and (moved < -min_travel or pressed < -min_pressure):
        detail += '; it went the other way: is the valve range (valve_*_voltage) right?'
    return Check('response', passed, detail)


def back_to_centre(speed_driven: float, speed_after: float, fraction: float = 0.25) -> Check:
    """After a valid centre command the piston slows to at most ``fraction`` of its driven
    speed [m/s] (closed chambers stop it; a creep is allowed). Not judged (information) when
    the drive did not move it."""
    if not abs(speed_driven) >= MIN_SPEED:
        return Check('back to centre', None, 'not judged: the probe did not move the piston')
    passed = bool(abs(speed_after) <= fraction * abs(speed_driven))
    return Check('back to centre', passed,
                 f'{abs(speed_after) * 1e3:.1f} mm/s after centring, driven '
                 f'{abs(speed_driven) * 1e3:.1f} mm/s (at most {fraction:.0%})')


def volts(valve) -> str:
    return f'{valve.minimum:g}/{valve.centre:g}/{valve.maximum:g} V'


def declared_range(declared, own) -> Check:
    """The driver's declared ``ValveRange`` (None: it declares none) against the checker's."""
    if declared is None:
        return Check('valve range', None, f'the driver declares none; the checker\'s '
                     f'{volts(own)} is tried with pulses of its centre')
    if declared != own:
        return Check('valve range', False, f'the driver declares {volts(declared)}, the checker '
                     f'has {volts(own)}: give check_driver the driver\'s valve_min/centre/'
                     'max_voltage (nothing was driven)')
    return Check('valve range', True, f'the driver declares {volts(declared)}, as the checker')


def centre_pulse(centre: float, length: float, moved: float,
                 min_travel: float = RESPONSE_TRAVEL) -> Check:
    """A pulse of ``length`` [s] at the checker's ``centre`` [V] moved the piston at most
    ``moved`` [m] (pulse and watch): the valve is centred there when under ``min_travel``."""
    if moved > min_travel:
        return Check('valve centre', False, f'the valve is not centred at {centre:.1f} V: a '
                     f'{length * 1e3:g} ms pulse moved the piston {moved * 1e3:.1f} mm, so the '
                     'checker stopped commanding (the driver\'s fail-safe centres the valve); '
                     'is the valve range (valve_*_voltage) right?')
    return Check('valve centre', True, f'pulses of {centre:g} V up to {length * 1e3:g} ms moved '
                 f'the piston {moved * 1e3:.2f} mm (at most {min_travel * 1e3:g} mm)')


@dataclass(frozen=True)
class Drive:
    """One drive of the fail-safe test: the signal's rate of change just before the stop time
    (``before``) and in the window after it (``after``), in the drive's direction."""

    before: float
    after: float

    @property
    def ratio(self) -> float:
        return self.after / self.before if self.before else float('nan')


def drive_rates(stamps_ns, values, direction: int, stop_ns: int, after_ns: int,
                window_ns: int) -> Drive:
    """The ``Drive`` of a drive toward ``direction`` stopped at ``stop_ns``: rates of change of
    ``values`` over the ``window_ns`` before the stop and over the ``window_ns`` from
    ``after_ns`` after it."""
    return Drive(
        direction * rate_of_change(stamps_ns, values, stop_ns - window_ns, stop_ns + 1),
        direction * rate_of_change(stamps_ns, values, stop_ns + after_ns,
                                   stop_ns + after_ns + window_ns))


def fail_safe(name: str, run: Drive, held: Drive, centred: Drive, signal: str,
              min_separation: float = MIN_SEPARATION) -> Check:
    """Whether the valve was centred in ``run``: its ratio nearer that of the ``centred``
    reference than that of the ``held`` one. ``signal`` names what the ratios are of."""
    if not np.isfinite(held.ratio - centred.ratio) or not np.isfinite(run.ratio):
        return Check(name, False, f'inconclusive: the {signal} did not change enough to tell')
    separation = held.ratio - centred.ratio
    detail = (f'{signal} ratio {run.ratio:.2f} (valve held {held.ratio:.2f}, centred '
              f'{centred.ratio:.2f}; centred below {(held.ratio + centred.ratio) / 2:.2f})')
    if separation < min_separation:
        return Check(name, False, 'inconclusive: held and centred valves look alike (' + detail
                     + '); try a larger probe_opening or fail_safe_margin')
    return Check(name, bool(run.ratio < (held.ratio + centred.ratio) / 2.0), detail)


def lockstep_fail_safe(name: str, stamps_after_stop_ns, stop_ns: int) -> Check:
    """Lockstep: no state newer than the last answered one (``stop_ns``) without a valid
    answer."""
    stamps = np.asarray(stamps_after_stop_ns, dtype=np.int64)
    advanced = int(np.sum(stamps > stop_ns))
    republished = int(np.sum(stamps == stop_ns))
    return Check(name, advanced == 0,
                 f'{advanced} new states without a valid answer ({republished} re-published)')
