"""Benchmarks (run by hand: `make bench`; never part of the tests). Prints ratios measured in
this one run next to the absolute times.

* plant: one 1 ms tick (Plant.step, the node's path) per bore: median and p99;
* batch: the 27-trial design x 8 s through the compiled closed loop (trials in parallel), as x
  real time, and the same trials one at a time;
* controller: one scalar inference (FuzzyPD.infer_scalar, the node's path) against scikit-fuzzy's
  ControlSystemSimulation for an equivalent system (same MFs and rules, centroid on a fine
  universe: scikit-fuzzy has no Sugeno inference), same run;
* the node graphs (``--graphs``, a few minutes): bench_lockstep.py and bench_realtime.py, each
  against the bare ping-pong of the same run, with plant and controller at SCHED_FIFO 10 as
  tools/launch_graph.py starts them (``--normal-priority`` for the nodes' defaults).
"""

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numba
import numpy as np

from pneu_analysis.design import Design
from pneu_fuzzy_controller.fuzzy_pd import FuzzyPD
from pneu_offline import closed_loop
from pneu_offline.batch import run_design
from pneu_plant.model import Plant, PlantParams


def timed(function, repeats):
    samples = np.empty(repeats)
    for i in range(repeats):
        start = time.perf_counter_ns()
        function()
        samples[i] = time.perf_counter_ns() - start
    return np.median(samples) / 1e3, np.percentile(samples, 99) / 1e3  # [us]


def bench_plant():
    for bore in (0.006, 0.025, 0.05):
        plant = Plant(dataclasses.replace(PlantParams.default(), bore=bore))
        state = plant.initial_state()
        plant.step(state, 3.0)
        median, p99 = timed(lambda plant=plant, state=state: plant.step(state, 3.0), 20000)
        print(f'plant tick d = {bore * 1e3:4.0f} mm: median {median:6.1f} us, p99 {p99:6.1f} us '
              f'(target 100 / 250 us)')


def bench_batch(repeats=5):
    design, params, controller = Design.paper_full_factorial(), PlantParams.default(), \
        FuzzyPD.default()
    run_design(design, params, controller, duration=0.01)  # compile, start the threads
    trials = [design.plant_params(params, i) for i in range(len(design.runs))]

    def parallel():
        run_design(design, params, controller, duration=8.0)

    def serial():  # the same 27 trials one at a time, on one thread
        for trial in trials:
            closed_loop.simulate(trial, controller, 0.1, 8.0)

    elapsed = timed(parallel, repeats)[0] * 1e-6  # median [s]
    one_thread = timed(serial, repeats)[0] * 1e-6
    simulated = 27 * 8.0
    print(f'batch 27 x 8 s (median of {repeats}): {elapsed:.3f} s wall = '
          f'{simulated / elapsed:.0f}x real time (target >= 1000x) on '
          f'{numba.get_num_threads()} threads; one trial at a time {simulated / one_thread:.0f}x, '
          f'so the threads give {one_thread / elapsed:.2f}x')


def skfuzzy_system():
    import skfuzzy
    from skfuzzy import control

    fis = FuzzyPD.default().fis
    e = control.Antecedent(np.linspace(-5, 5, 201), 'e')
    de = control.Antecedent(np.linspace(-1, 1, 101), 'de')
    u = control.Consequent(np.linspace(0, 5, 501), 'u')
    for variable, antecedent in zip(fis.inputs, (e, de), strict=True):
        for term in variable.terms:
            antecedent[term.name] = skfuzzy.trapmf(antecedent.universe, list(term.trapezoid()))
    for term in fis.output.terms:
        u[term.name] = skfuzzy.trimf(u.universe, [term.params[0] - 0.25, term.params[0],
                                                  term.params[0] + 0.25])
    rules = [control.Rule(e[fis.inputs[0].terms[r.antecedent[0] - 1].name]
                          & de[fis.inputs[1].terms[r.antecedent[1] - 1].name],
                          u[fis.output.terms[r.consequent - 1].name]) for r in fis.rules]
    # cache=False: the simulation would otherwise return a cached answer for repeated inputs.
    return control.ControlSystemSimulation(control.ControlSystem(rules), cache=False)


def bench_controller():
    controller = FuzzyPD.default()
    ours, ours_p99 = timed(lambda: controller.infer_scalar(1.3, -0.2), 50000)
    simulation = skfuzzy_system()

    def library():
        simulation.input['e'] = 1.3
        simulation.input['de'] = -0.2
        simulation.compute()

    theirs, _ = timed(library, 200)
    print(f'fuzzy inference: median {ours:.2f} us (p99 {ours_p99:.2f}), scikit-fuzzy '
          f'{theirs:.0f} us: {theirs / ours:.0f}x faster (targets 20 us, 500x)')


def bench_graphs(normal_priority: bool):
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import bench_lockstep
    import bench_realtime

    priority = [] if normal_priority else [
        '--plant-arg', 'realtime_priority:=10', '--controller-arg', 'realtime_priority:=10']
    bench_lockstep.main(priority)
    bench_realtime.main(priority)


if __name__ == '__main__':
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--graphs', action='store_true', help='also the node-graph benchmarks')
    parser.add_argument('--normal-priority', action='store_true',
                        help='graphs: plant and controller at the nodes\' default priority')
    options = parser.parse_args()
    bench_plant()
    bench_batch()
    bench_controller()
    if options.graphs:
        bench_graphs(options.normal_priority)
