# Desirability goals for `analyze --goals` (the README's example): one entry per response that
# takes part; bounds default to the observed range. Here: settle fast, keep the overshoot small,
# and aim the largest force at 200 N in a 50-400 N window, twice as important as the others.
Ts: minimize
OS: minimize
Fmax: {goal: target, low: 50.0, high: 400.0, target: 200.0, importance: 2.0}
