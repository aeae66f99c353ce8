"""Fill the numba cache of the installed rig packages, or verify that a fresh process uses it.

    python3 tools/warm_numba.py            compile every cached function once (image build,
                                           make setup)
    python3 tools/warm_numba.py --verify   fail unless all of them load from the cache

The nodes compile with ``cache=True``: a container without a cache spends ~7 s compiling before
the plant answers, longer than the experiment waits for its peers. The image runs this after
``colcon build`` with the installed packages on the path, as the user the container runs as, so
the cache files land where numba looks at run time: the ``__pycache__`` next to each installed
module (numba takes that folder only if the process may write to it; else it falls back to a
per-user folder, i.e. a cold cache). ``--verify`` then runs in a new process and checks that every
compiled function was loaded from there and none compiled again.

The calls go through the packages' public API, with the argument types the nodes and the batch
path use; a cached function none of them reaches is reported, so a new ``@njit(cache=True)``
function cannot go uncached unnoticed.
"""

import importlib
import sys
from pathlib import Path

import numpy as np
from numba.core.registry import CPUDispatcher

MODULES = ('pneu_plant.kernel', 'pneu_fuzzy_controller.fuzzy_pd', 'pneu_offline.closed_loop',
           'pneu_offline.calibration.replay')


def exercise():
    """Call every compiled function through the API the nodes and the batch path use."""
    from pneu_fuzzy_controller.fuzzy_pd import FuzzyPD
    from pneu_offline import closed_loop
    from pneu_offline.calibration import replay
    from pneu_plant.model import Plant, PlantParams

    params = PlantParams.default()
    plant = Plant(params)
    state = plant.step(plant.initial_state(), 3.0)
    plant.rhs(0.0, state, 3.0)
    plant.simulate(state, np.full(3, 3.0))
    plant.stop_force(plant.initial_state())
    controller = FuzzyPD.default()
    controller.step(0.0, 0.1, 1e-3)
    controller.infer(np.zeros(2), np.zeros(2))
    closed_loop.simulate(params, controller, 0.1, 0.01)
    replay._replay_many(np.array([params.kernel_array()]), np.array([plant.initial_state()]),
                        np.full((1, 3), 3.0), np.array([3]), np.empty((1, 4, 5)))


def cached_functions():
    """(module, name, dispatcher) for every ``cache=True`` numba function of MODULES."""
    found = []
    for module_name in MODULES:
        module = importlib.import_module(module_name)
        for name, value in vars(module).items():
            if isinstance(value, CPUDispatcher) and value.__module__ == module_name and \
                    type(value._cache).__name__ != 'NullCache':
                found.append((module, name, value))
    return found


def problems(verify):
    """What is wrong with the cache after ``exercise()``: uncompiled, misplaced or recompiled."""
    result = []
    functions = cached_functions()
    if not functions:
        result.append(f'no cached numba functions found in {", ".join(MODULES)}')
    for module, name, dispatcher in functions:
        where = f'{module.__name__}.{name}'
        if not dispatcher.signatures:
            # A function only called from compiled code is linked into its callers' cached
            # code: loading them from the cache does not load it.
            if not verify:
                result.append(f'{where}: not compiled by the warm-up (call it from exercise())')
            continue
        expected = Path(module.__file__).resolve().parent / '__pycache__'
        if Path(dispatcher.stats.cache_path).resolve() != expected:
            result.append(f'{where}: cached in {dispatcher.stats.cache_path}, not next to the '
                          f'installed module ({expected}): is that folder writable?')
        if verify and (dispatcher.stats.cache_misses or not dispatcher.stats.cache_hits):
            result.append(f'{where}: compiled again, the cache missed for '
                          f'{sorted(map(str, dispatcher.stats.cache_misses))}')
    return result


def _no_cached_overload(*_args, **_kwargs):
    return None  # a cache miss


def main(argv):
    verify = argv == ['--verify']
    if argv and not verify:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    if not verify:
        for _, _, dispatcher in cached_functions():
            dispatcher._cache.flush()  # empty the index: every function compiles once
            # and is compiled here even if another process (a node of a concurrent run) saved
            # it since the flush: a caller loaded from the cache leaves its callees uncompiled.
            dispatcher._cache.load_overload = _no_cached_overload
    exercise()
    issues = problems(verify)
    for issue in issues:
        print(f'warm_numba: {issue}', file=sys.stderr)
    if not issues:
        count = sum(bool(d.signatures) for _, _, d in cached_functions())
        print(f'warm_numba: {count} functions {"loaded from" if verify else "compiled into"} '
              'the cache')
    return 1 if issues else 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
