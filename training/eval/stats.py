"""How sure an evaluation is: a confidence interval for a success rate and exact tests between two policies.

With 20 episodes a success rate is known to about ±20 points, so two rows of an ablation are told apart only by a
test. Evaluations of one task use the same seeds (``training.eval.report.eval_seeds``), i.e. the same scenes, so
the paired test (McNemar, exact) is the one to read; Fisher's exact test is for evaluations on different seeds.
"""

from __future__ import annotations

import math


def _check_counts(k: int, n: int, name: str) -> None:
    for field, v in ((f"{name}_successes", k), (f"{name}_episodes", n)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise ValueError(f"{field}: must be a non-negative integer, got {v!r}")
    if k > n:
        raise ValueError(f"{name}_successes: {k} is more than the {n} episodes")


def wilson_interval(k: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson score interval of a success rate k / n (95 % for the default z); (0, 1) when n == 0."""
    _check_counts(k, n, "rate")
    if n == 0:
        return 0.0, 1.0
    p, z2 = k / n, z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def _two_sided(pmf: list[float], observed: int) -> float:
    """Sum of the outcomes no more likely than the observed one (the usual exact two-sided p-value)."""
    cut = pmf[observed] * (1 + 1e-9)
    return min(1.0, sum(p for p in pmf if p <= cut))


def fisher_exact(k1: int, n1: int, k2: int, n2: int) -> float:
    """Two-sided p-value of Fisher's exact test: are k1 / n1 and k2 / n2 successes from one rate?"""
    _check_counts(k1, n1, "a")
    _check_counts(k2, n2, "b")
    total, succ = n1 + n2, k1 + k2
    lo, hi = max(0, succ - n2), min(succ, n1)
    denom = math.comb(total, succ)
    pmf = [0.0] * (n1 + 1)
    for x in range(lo, hi + 1):
        pmf[x] = math.comb(n1, x) * math.comb(n2, succ - x) / denom
    return _two_sided([pmf[x] for x in range(lo, hi + 1)], k1 - lo)


def mcnemar_exact(a_only: int, b_only: int) -> float:
    """Two-sided exact McNemar p-value on paired episodes: ``a_only`` seeds where only A succeeded, ``b_only``
    where only B did (seeds where both or neither succeeded carry no information)."""
    _check_counts(a_only, a_only, "a_only")
    _check_counts(b_only, b_only, "b_only")
    n = a_only + b_only
    if n == 0:
        return 1.0
    pmf = [math.comb(n, x) / 2 ** n for x in range(n + 1)]
    return _two_sided(pmf, a_only)


def paired(a: list[dict], b: list[dict]) -> dict:
    """Compare two evaluations' episode records (``{"seed", "success", "score"}``) on the seeds both ran:
    successes of each, the discordant counts, McNemar's p and the mean score difference B - A."""
    sa = {int(e["seed"]): e for e in a}
    sb = {int(e["seed"]): e for e in b}
    seeds = sorted(sa.keys() & sb.keys())
    a_only = sum(1 for s in seeds if sa[s]["success"] and not sb[s]["success"])
    b_only = sum(1 for s in seeds if sb[s]["success"] and not sa[s]["success"])
    n = len(seeds)
    diff = sum(sb[s]["score"] - sa[s]["score"] for s in seeds) / n if n else 0.0
    return {"seeds_n": n, "a_successes": sum(1 for s in seeds if sa[s]["success"]),
            "b_successes": sum(1 for s in seeds if sb[s]["success"]), "a_only": a_only, "b_only": b_only,
            "mcnemar_p": round(mcnemar_exact(a_only, b_only), 4), "score_diff_b_minus_a": round(diff, 4)}
