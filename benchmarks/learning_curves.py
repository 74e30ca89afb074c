"""What the training benchmarks read off a learning curve, and their summary over seeds.

A trainer's record (:func:`qpjax.envs.training.train`, :func:`qpjax.envs.apg.train`)
holds the raw curve: evaluations ``c_i = (step_i, wall_s_i, success_i, …)``,
``i = 0 … n−1``, in training order. For a level ``ℓ`` (90 %: ``ℓ = 0.9``):

    reached(ℓ) = min { i : success_i ≥ ℓ }                      (first touch)
    held(ℓ)    = min { i : success_j ≥ ℓ  for every j ≥ i }     (kept from then on)

:func:`read_off` adds to a record

    steps_to_90      = step_{reached(0.9)}
    wall_s_to_90     = wall_s_{reached(0.9)}
    steps_to_90_held = step_{held(0.9)}
    final_success    = success_{n−1}

each ``None`` where the set is empty (or the curve is). :func:`summarize` gives,
per variant (a record's ``label``) over its seeds, the mean, min and max of the
final success and of ``steps_to_90`` and ``steps_to_90_held``, and the mean of
``wall_s_to_90``.
"""

from __future__ import annotations

import numpy as np

READ_OFFS = ("steps_to_90", "wall_s_to_90", "steps_to_90_held", "final_success")


def held_from(curve: list[dict], level: float = 0.9) -> dict | None:
    """The evaluation ``c_{held(level)}``: the first from which every later one has
    ``success ≥ level`` (``None`` when the last is below)."""
    held = None
    for c in curve:
        held = (held or c) if c["success"] >= level else None
    return held


def _read_offs(curve: list[dict]) -> dict:
    reached = [c for c in curve if c["success"] >= 0.9]
    held = held_from(curve)
    return {
        "steps_to_90": reached[0]["step"] if reached else None,
        "wall_s_to_90": reached[0]["wall_s"] if reached else None,
        "steps_to_90_held": held["step"] if held else None,
        "final_success": curve[-1]["success"] if curve else None,
    }


def read_off(record: dict) -> dict:
    """A copy of a trainer's ``record`` with :data:`READ_OFFS` computed from its
    ``"curve"`` (see the module docstring), placed right after the curve (the key
    order of the result files)."""
    values = _read_offs(record["curve"])
    out = {}
    for key, value in record.items():
        if key in values:
            continue
        out[key] = value
        if key == "curve":
            out.update(values)
    return out


def summarize(runs: list[dict]) -> dict:
    """Per variant (``label``): seeds, final success and env steps / wall time to 90 %
    success, first reached and held from then on (mean, min, max over seeds).

    A run's read-offs are its own where it has them, else :func:`read_off`'s. A goal
    that some seed did not reach has ``None`` (JSON ``null``) as its mean and max,
    the min over the seeds that reached it (``None`` if none did), and the count of
    the others in ``not_reached`` / ``not_held``: a budget is no time to 90 %."""

    def stats(values):
        reached = [v for v in values if v is not None]
        every = len(reached) == len(values)
        return (
            float(np.mean(reached)) if every and reached else None,
            (min(reached) if reached else None),
            (max(reached) if every and reached else None),
        )

    out = {}
    for label in dict.fromkeys(r["label"] for r in runs):
        rs = [{**read_off(r), **r} for r in runs if r["label"] == label and r["curve"]]
        if not rs:
            continue
        steps = [r["steps_to_90"] for r in rs]
        held_steps = [r["steps_to_90_held"] for r in rs]
        wall = [r["wall_s_to_90"] if r["steps_to_90"] is not None else None for r in rs]
        final = [r["final_success"] for r in rs]
        s_mean, s_min, s_max = stats(steps)
        h_mean, h_min, h_max = stats(held_steps)
        out[label] = {
            "seeds": [r["seed"] for r in rs],
            "finished": all(r["finished"] for r in rs),
            "final_success_mean": float(np.mean(final)),
            "final_success_min": float(np.min(final)),
            "final_success_max": float(np.max(final)),
            "steps_to_90_mean": s_mean,
            "steps_to_90_min": None if s_min is None else int(s_min),
            "steps_to_90_max": None if s_max is None else int(s_max),
            "wall_s_to_90_mean": stats(wall)[0],
            "not_reached": sum(v is None for v in steps),
            # from which evaluation on success stayed >= 90 %
            "steps_to_90_held_mean": h_mean,
            "steps_to_90_held_min": None if h_min is None else int(h_min),
            "steps_to_90_held_max": None if h_max is None else int(h_max),
            "not_held": sum(v is None for v in held_steps),
        }
        if all("violations" in r for r in rs):
            out[label]["violations"] = violation_totals([r["violations"] for r in rs])
    return out


def violation_totals(counts: list[dict]) -> dict:
    """The training episodes' hard-limit violations summed over runs
    (``ViolationCounter.summary`` records): ``episodes``, ``steps`` and per
    violation ``{"steps", "episodes"}``."""
    out = {"episodes": sum(c["episodes"] for c in counts), "steps": sum(c["steps"] for c in counts)}
    for name in dict.fromkeys(k for c in counts for k in c if k not in ("episodes", "steps")):
        out[name] = {
            "steps": sum(c.get(name, {}).get("steps", 0) for c in counts),
            "episodes": sum(c.get(name, {}).get("episodes", 0) for c in counts),
        }
    return out
