"""``python -m training.eval.compare A B``: is B's evaluation better than A's, or within the noise?

Both are ``eval.json`` files (or folders holding one) of the same task and object set. On the seeds both ran it
prints each one's successes with the 95 % Wilson interval, the seeds only one of them solved, McNemar's exact p
(paired: the same seeds are the same scenes) and the mean score difference; the last line is one JSON object.
Different evaluators or settings are allowed (that is what one compares) and printed.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from training.eval.merge import load_report
from training.eval.stats import fisher_exact, paired, wilson_interval

_SAME = ("task", "objects")


def compare_reports(a: dict, b: dict) -> dict:
    """The paired comparison of two reports; ValueError naming the field when they are not of one task/object
    set, or share no seed."""
    for k in _SAME:
        if a[k] != b[k]:
            raise ValueError(f"{k}: {a['_path']} has {a[k]!r}, {b['_path']} has {b[k]!r}")
    result = paired(a["episodes"], b["episodes"])
    if result["seeds_n"] == 0:
        raise ValueError(f"seeds: {a['_path']} and {b['_path']} ran no seed in common")
    n = result["seeds_n"]
    for side in ("a", "b"):
        lo, hi = wilson_interval(result[f"{side}_successes"], n)
        result[f"{side}_ci95"] = [round(lo, 4), round(hi, 4)]
    # unpaired, on every episode of each (what one would read if the seeds were not the same scenes)
    wins = [sum(1 for e in r["episodes"] if e["success"]) for r in (a, b)]
    result["fisher_p_all_episodes"] = round(fisher_exact(wins[0], len(a["episodes"]), wins[1], len(b["episodes"])), 4)
    return {"task": a["task"], "objects": a["objects"], "a": a["_path"], "b": b["_path"],
            "a_evaluator": a["evaluator"], "b_evaluator": b["evaluator"],
            "settings_differ": {k: [a["settings"].get(k), b["settings"].get(k)]
                                for k in sorted(set(a["settings"]) | set(b["settings"]))
                                if a["settings"].get(k) != b["settings"].get(k)}, **result}


def text(r: dict) -> str:
    n = r["seeds_n"]
    lines = [f"{r['task']} ({r['objects']} objects), {n} common seeds"]
    for side in ("a", "b"):
        lo, hi = r[f"{side}_ci95"]
        lines.append(f"  {side.upper()} {r[side]} [{r[f'{side}_evaluator']}]: {r[f'{side}_successes']}/{n} "
                     f"(95 % CI {100 * lo:.0f}-{100 * hi:.0f} %)")
    if r["settings_differ"]:
        lines.append("  settings differ: " + ", ".join(f"{k} {v[0]!r} -> {v[1]!r}"
                                                       for k, v in r["settings_differ"].items()))
    lines.append(f"  only A solved {r['a_only']} seeds, only B {r['b_only']}: McNemar exact p = {r['mcnemar_p']:.3f}; "
                 f"mean score B - A = {r['score_diff_b_minus_a']:+.2f}; unpaired Fisher p = {r['fisher_p_all_episodes']:.3f}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m training.eval.compare", description=__doc__.split("\n\n")[0])
    ap.add_argument("a", type=Path, help="eval.json (or its folder): the reference")
    ap.add_argument("b", type=Path, help="eval.json (or its folder): the candidate")
    args = ap.parse_args(argv)
    try:
        r = compare_reports(load_report(args.a), load_report(args.b))
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(text(r))
    print(json.dumps(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
