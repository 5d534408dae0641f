#!/usr/bin/env python3
"""SciPy's answers for the statistics in server/src/analytics/stats.rs.

Generates data from a fixed seed and writes tests/reference/stats_fixture.json with SciPy's
results: Welch's t-test (`scipy.stats.ttest_ind(equal_var=False, alternative=...)`: t, df, p),
means, sample SDs (ddof=1), standard errors (`scipy.stats.sem`) and Likert summaries. The Rust
tests (`cargo test -p server analytics::reference`) compare to 1e-9.

    pip install scipy numpy && python3 tests/reference/stats_reference.py

Degenerate cases (empty group, n = 1, zero variance) are recorded with the answer the server
defines for them (a typed "insufficient data" reason) next to what SciPy itself returns
(NaN or inf), so the fixture documents both.
"""
import json
import math
import pathlib

import numpy as np
import scipy
from scipy import stats

rng = np.random.default_rng(20250101)
out = {"generator": "tests/reference/stats_reference.py", "scipy": scipy.__version__,
       "numpy": np.__version__, "summaries": [], "likert": [], "ttests": [], "degenerate": []}


def fnum(x):
    x = float(x)
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return x


def summary(name, xs):
    xs = np.asarray(xs, dtype=float)
    out["summaries"].append({
        "name": name, "values": xs.tolist(), "n": int(xs.size),
        "mean": float(np.mean(xs)), "sd": float(np.std(xs, ddof=1)),
        "se": float(stats.sem(xs, ddof=1)),
    })


def likert(name, scores):
    s = np.asarray(scores, dtype=int)
    out["likert"].append({
        "name": name, "scores": s.tolist(), "n": int(s.size), "mean": float(np.mean(s)),
        "sd": float(np.std(s, ddof=1)), "se": float(stats.sem(s, ddof=1)),
        "distribution": [int(np.sum(s == v)) for v in range(1, 6)],
        "mean_minus_ideal": float(np.mean(s) - 3.0),
        "mean_abs_distance_from_ideal": float(np.mean(np.abs(s - 3))),
    })


def ttest(name, a, b):
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    for alt in ("two-sided", "greater", "less"):
        r = stats.ttest_ind(a, b, equal_var=False, alternative=alt)
        out["ttests"].append({
            "name": f"{name} ({alt})", "a": a.tolist(), "b": b.tolist(), "alternative": alt,
            "t": float(r.statistic), "df": float(r.df), "p": float(r.pvalue),
            "reject_at_0_05": bool(r.pvalue < 0.05),
        })


# Real-valued samples of several sizes and spreads (attempts, agreement %, ...).
for i, (n, mu, sigma) in enumerate([(5, 4.0, 3.6), (17, 2.0, 1.7), (40, 77.0, 18.0), (2, 1.0, 0.5), (200, 0.0, 1.0)]):
    summary(f"normal-{i} n={n}", rng.normal(mu, sigma, n))
summary("integers 1..5", [1, 2, 3, 4, 5])
summary("large offset", (1e6 + rng.normal(0, 1, 30)).tolist())

# Likert answers, 1-5, skewed in different ways (Day-1 too large, Day-2 about right, ...).
for i, p in enumerate([[0.05, 0.1, 0.2, 0.35, 0.3], [0.05, 0.15, 0.6, 0.15, 0.05], [0.0, 0.0, 0.1, 0.3, 0.6]]):
    for n in (9, 8, 60):
        likert(f"likert-{i} n={n}", rng.choice([1, 2, 3, 4, 5], size=n, p=p))
likert("all 5", [5, 5, 5, 5])

# Welch t-tests: Day-1 vs Day-2 style Likert groups, unequal sizes and variances, one group
# with zero variance (defined: its variance contributes 0), and far-apart groups (tiny p).
day1 = rng.choice([1, 2, 3, 4, 5], size=9, p=[0.0, 0.1, 0.2, 0.4, 0.3])
day2 = rng.choice([1, 2, 3, 4, 5], size=8, p=[0.05, 0.15, 0.6, 0.15, 0.05])
ttest("day1 vs day2 likert", day1, day2)
ttest("unequal n and variance", rng.normal(5, 1, 12), rng.normal(4, 3, 30))
ttest("identical means", [1, 2, 3, 4, 5], [1, 2, 3, 4, 5])
ttest("one group constant", [3, 3, 3, 3], [2, 4, 5, 3, 4, 5])
ttest("n = 2 each", [1.0, 2.0], [2.5, 4.0])
ttest("far apart", rng.normal(100, 1, 25), rng.normal(0, 1, 25))
ttest("large samples", rng.normal(0.1, 1, 500), rng.normal(0, 1.3, 700))


def degenerate(name, a, b, expect):
    with np.errstate(all="ignore"):
        import warnings
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                r = stats.ttest_ind(np.asarray(a, float), np.asarray(b, float), equal_var=False)
                scipy_t, scipy_p = fnum(r.statistic), fnum(r.pvalue)
            except Exception as e:  # pragma: no cover - depends on the SciPy version
                scipy_t, scipy_p = f"error: {e}", None
    out["degenerate"].append({"name": name, "a": list(map(float, a)), "b": list(map(float, b)),
                              "expect": expect, "scipy_t": scipy_t, "scipy_p": scipy_p})


degenerate("empty group", [], [1, 2, 3], "empty_group")
degenerate("n = 1", [4], [1, 2, 3], "group_too_small")
degenerate("both zero variance", [3, 3, 3], [4, 4], "zero_variance")
degenerate("both zero variance, same mean", [3, 3], [3, 3, 3], "zero_variance")

path = pathlib.Path(__file__).with_name("stats_fixture.json")
path.write_text(json.dumps(out, indent=1) + "\n")
print(f"wrote {path} ({len(out['ttests'])} t-tests, {len(out['summaries'])} summaries, {len(out['likert'])} Likert sets)")
