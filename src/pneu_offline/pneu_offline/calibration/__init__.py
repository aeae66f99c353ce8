"""``ros2 run pneu_offline calibrate``: fit plant parameters to recorded trials (the rig's
digital twin), ROS-free: the recorded valve commands are replayed open loop through the compiled
plant kernel and the free parameters are fitted to the recorded position and chamber pressures.

    calibrate --mcap DIR [DIR_OR_FILE ...] --free NAME[,NAME...] --out DIR
              [--plant-params YAML] [--factors YAML] [--bounds NAME=LOW:HIGH ...]
              [--position-noise M] [--pressure-noise PA] [--command-delay S]
              [--max-residual K]

Writes into ``--out``: ``calibrated.yaml`` (a ROS 2 parameters file: the base set with the fitted
values, for ``ros2 run pneu_plant plant --ros-args --params-file`` and ``batch
--plant-params``), ``calibration.json`` (values, standard errors, correlations, residuals,
inputs), ``calibration.html`` and one ``calibration_<file>.png`` per trial beside it. Bad input:
``calibrate: <message>`` on stderr, exit status 2, nothing in ``--out`` touched.

Method (each a documented choice):

* Trials. Each MCAP file is one trial; its ``trial`` metadata record gives the factors (in the
  units of the factors file, converted with its ``to_si``) and the valve's voltage range
  (``valve_min_voltage``/``valve_centre_voltage``/``valve_max_voltage``, default the paper's
  0/2.5/5 V). The model starts from the first sample (position, velocity, both pressures; a
  pressure never recorded comes from the parameters' initial state, an unrecorded velocity is
  0: the trial starts at rest). The recorded position and pressures there are fitted with the
  parameters (within 10 noise scales): replayed open loop, the noise of that one sample would
  stay in the whole trace (a position offset, a pressure offset while the chamber fills choked)
  and bias the parameters.
* Commands onto the model's 1 ms ticks. A command carries the stamp of the state it answers; it
  takes effect ``--command-delay`` later (default 0) and is held until the next one (zero-order
  hold, clamped to the valve's range as the driver's gate clamps it). Tick k, [k, k + 1) ms
  after the first sample, gets the command in effect at its midpoint. In lockstep a command
  drives exactly the tick after the state it answers, and so it does in realtime when it
  arrives within that tick (the emulator applies the held command at the next tick boundary),
  so delay 0 replays the emulator exactly; a physical driver applies a command on arrival, so
  give its median loop latency (its diagnostics report it): the midpoint rule then places each
  change within half a tick, unbiased. A command gap longer than the driver contract's watchdog
  timeout centres the valve, as every driver does.
* The model is compared with the measurements at the measured stamps (states linearly
  interpolated between ticks), so recordings of a physical rig (no 1 ms grid, dropped samples)
  need no resampling of the measurements.
* Residuals: model minus measurement, each divided by its signal's noise scale
  (``--position-noise``, ``--pressure-noise``: transducer noise, or the agreement one expects of
  the model), for x, P1 and P2 at every recorded sample of every trial. Loss: soft L1 with
  f_scale = 3 noise scales (quadratic inside, linear beyond), so the samples of a trial that
  hits an end stop or a saturated transducer the model does not reproduce cannot dominate.
* Parameters are fitted normalised (value / start value, or / bound width when the start is 0)
  inside bounds: the parameter's ``ParameterSpec`` range, for a positive start value narrowed to
  [start / 10, 10 start] (a calibration corrects a physically consistent base set, it does not
  search decades), unless ``--bounds`` sets them (within the ParameterSpec range), and narrowed
  by the cross-parameter rules of ``pneu_plant.params.validate``. Friction and valve values are
  those at their reference bores (``pneu_plant.params``): every trial's bore scales them.
* Global stage (``search``): the local fit from the base set alone stops in local minima when
  the rig is tens of percent off it, so a Latin hypercube over the bounds is replayed first and
  the free parameters are fitted locally from the base set and the best distinct points; the
  best result starts the full fit. ``calibration.json`` lists the starts and their costs.
* Identifiability: the singular values of the scaled Jacobian of the free parameters and, in
  words, the combinations the data leave undetermined (``fit.identifiability``).
* Standard errors: covariance s^2 (J^T J)^-1 from the (loss-weighted) Jacobian J of the
  normalised residuals at the optimum (SVD pseudo-inverse; a rank-deficient J leaves the
  parameters of its null directions unidentified: infinite errors; the others keep theirs),
  s^2 = 2 cost / (n - p), the residual variance per degree of freedom, so errors stay honest
  when a noise scale is mis-stated. They assume independent residuals: the time-correlated
  model error of a physical rig makes them a lower bound.
* A trial the model cannot follow is an error: a recorded position outside the stroke, a
  pressure that is not absolute, a residual RMS above ``--max-residual`` noise scales after the
  fit (only after the global stage; the message names the worst trial and signal and says
  whether the starts agreed), or a simulation that leaves the physical range.

The package: ``loading`` (trials and free parameters), ``replay`` (the recordings through the
plant), ``search`` (the global stage), ``fit``, ``report`` (the output files) and ``cli``
(``main``). Its public names are importable from here.
"""

from pneu_offline.calibration.cli import main
from pneu_offline.calibration.fit import Fit, fit
from pneu_offline.calibration.loading import (
    SIGNAL_UNITS,
    SIGNALS,
    CalibrationError,
    FreeParameter,
    InitialValue,
    Trial,
    check_recording,
    free_parameters,
    load_trial,
    parse_bounds,
    tick_voltages,
)
from pneu_offline.calibration.replay import (
    at_samples,
    check_followed,
    simulate_many,
    trial_residuals,
    trial_summary,
)

__all__ = ['SIGNALS', 'SIGNAL_UNITS', 'CalibrationError', 'Fit', 'FreeParameter', 'InitialValue',
           'Trial', 'at_samples', 'check_followed', 'check_recording', 'fit', 'free_parameters',
           'load_trial', 'main', 'parse_bounds', 'simulate_many', 'tick_voltages',
           'trial_residuals', 'trial_summary']
