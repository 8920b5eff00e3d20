"""Per-source sampling weights (the data composition of each training stage): a named registry like the configs.

The task-aligned mixes follow the paper's Appendix "Task-aligned data composition" (Table: total hours per source
for 1,000 ego : 1,000 glove : 110 robot demonstrations per task); weighting each source by its hours samples every
frame of the composition with the same probability, as training on the pooled data would. Stage 1 (Human-to-Robot
learning) uses broad ego data only; stage 3 (robot-domain refinement) robot data only (paper Alg. 1).
"""

from __future__ import annotations

from collections.abc import Mapping

from shared.episodes import SOURCES

# Paper Appendix, Table "Task-aligned data composition": hours of task ego (HT), glove (G), robot (R) data.
PAPER_TASK_HOURS = {
    "open_box": {"HT": 5.81, "G": 5.11, "R": 0.64},
    "glue_figure": {"HT": 4.16, "G": 4.37, "R": 0.48},
    "ice_water": {"HT": 3.09, "G": 3.07, "R": 0.51},
}

_MIXES: dict[str, dict[str, float]] = {
    "stage1_broad_ego": {"HB": 1.0},
    "stage2_open_box": dict(PAPER_TASK_HOURS["open_box"]),
    "stage2_glue_figure": dict(PAPER_TASK_HOURS["glue_figure"]),
    "stage2_ice_water": dict(PAPER_TASK_HOURS["ice_water"]),
    "stage3_robot": {"R": 1.0},
    "uniform": {s: 1.0 for s in SOURCES},
}


def check_weights(weights: Mapping[str, float]) -> dict[str, float]:
    """Validated per-source weights, normalised to sum 1; raises ValueError naming the bad field."""
    if not isinstance(weights, Mapping) or not weights:
        raise ValueError(f"weights: expected a non-empty mapping source -> weight, got {weights!r}")
    out = {}
    for source, w in weights.items():
        if source not in SOURCES:
            raise ValueError(f"weights: unknown source {source!r}; valid: {', '.join(SOURCES)}")
        try:
            w = float(w)
        except (TypeError, ValueError):
            raise ValueError(f"weights.{source}: expected a number, got {w!r}") from None
        if not w >= 0 or w == float("inf"):
            raise ValueError(f"weights.{source}: must be finite and >= 0, got {w}")
        out[source] = w
    total = sum(out.values())
    if total <= 0:
        raise ValueError(f"weights: at least one source needs a positive weight, got {out}")
    return {s: w / total for s, w in out.items() if w > 0}


def get_mix(name: str) -> dict[str, float]:
    """A registered mix by name (normalised weights); an unknown name lists the valid ones."""
    try:
        return check_weights(_MIXES[name])
    except KeyError:
        raise KeyError(f"unknown mix {name!r}; valid: {', '.join(sorted(_MIXES))}") from None


def mix_names() -> list[str]:
    return sorted(_MIXES)


def parse_weights(text: str) -> dict[str, float]:
    """``"HT=5.81,G=5.11,R=0.64"`` or a registered mix name -> normalised weights (for command lines)."""
    if "=" not in text:
        return get_mix(text.strip())
    pairs = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        key, sep, value = part.partition("=")
        if not sep:
            raise ValueError(f"weights: expected SOURCE=WEIGHT, got {part!r}")
        pairs[key.strip()] = value.strip()
    return check_weights(pairs)
