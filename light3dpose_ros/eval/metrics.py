"""Evaluation: MPJPE, PCP (Dong et al. 2019) and prediction-to-GT assignment.

- MPJPE: the mean Euclidean distance (metres; not squared, although the paper's text says
  "square distance", its numbers are in cm) over joints present in both the prediction and the GT
  of matched people. Predicted joints missing where the GT has one are counted apart.
- PCP: per limb of layout.PCP_PARTS, correct when the mean of its two joints' errors is below
  50% of the GT limb length; averaged over GT people (a missed person's parts are all wrong, a
  missing predicted joint makes its parts wrong).
- Assignment per frame by scipy.optimize.linear_sum_assignment on the mean joint distance; pairs
  farther than `max_distance` are not matches (a missed GT person and a false prediction).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from ..layout import CMU14_JOINTS, CMU14_LIMBS, PCP_PARTS
from ..types import Skeleton3D

UNMATCHABLE = 1e6


def as_array(pred: Sequence[Skeleton3D] | np.ndarray) -> np.ndarray:
    """People as (M, 14, 3) with NaN for missing joints."""
    if isinstance(pred, np.ndarray):
        return pred.reshape(-1, len(CMU14_JOINTS), 3).astype(np.float64)
    if len(pred) == 0:
        return np.zeros((0, len(CMU14_JOINTS), 3))
    return np.stack([p.joints for p in pred]).astype(np.float64)


def joint_errors(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Euclidean distance per joint (..., 14); NaN where either is missing."""
    return np.linalg.norm(pred - gt, axis=-1)


def mpjpe(pred: np.ndarray, gt: np.ndarray) -> float:
    """Mean Euclidean joint error of one person (joints present in both); NaN if none."""
    e = joint_errors(pred, gt)
    return float(np.nanmean(e)) if np.isfinite(e).any() else float("nan")


def limb_correct(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """(13,) float: 1 correct, 0 wrong (incl. missing prediction), NaN where the GT lacks it."""
    e = joint_errors(pred, gt)
    out = np.full(len(CMU14_LIMBS), np.nan)
    for l, (a, b) in enumerate(CMU14_LIMBS):
        length = np.linalg.norm(gt[a] - gt[b])
        if not np.isfinite(length):
            continue
        mean = 0.5 * (e[a] + e[b])
        out[l] = float(np.isfinite(mean) and mean < 0.5 * length)
    return out


@dataclass
class Match:
    """One frame's assignment: matched (pred, gt) index pairs, and the unmatched ones."""

    pairs: list[tuple[int, int]]
    missed: list[int]  # GT people without a prediction
    false: list[int]  # predictions without a GT person
    cost: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))


def match(pred: Sequence[Skeleton3D] | np.ndarray, gt: np.ndarray, max_distance: float = 0.5) -> Match:
    """Assign predictions to GT people (P, 14, 3) minimising the mean joint distance."""
    P_ = as_array(pred)
    G = np.asarray(gt, dtype=np.float64).reshape(-1, len(CMU14_JOINTS), 3)
    cost = np.full((len(P_), len(G)), UNMATCHABLE)
    if len(P_) and len(G):
        e = joint_errors(P_[:, None], G[None])  # (M, P, 14)
        ok = np.isfinite(e).any(-1)
        cost[ok] = np.nanmean(np.where(np.isfinite(e), e, np.nan)[ok], axis=-1)
    rows, cols = linear_sum_assignment(cost) if cost.size else (np.zeros(0, int),) * 2
    pairs = [(int(r), int(c)) for r, c in zip(rows, cols) if cost[r, c] <= max_distance]
    mp, mg = {p for p, _ in pairs}, {g for _, g in pairs}
    return Match(
        pairs, [g for g in range(len(G)) if g not in mg], [p for p in range(len(P_)) if p not in mp], cost
    )


def evaluate(
    preds: Sequence[Sequence[Skeleton3D] | np.ndarray], gts: Sequence[np.ndarray], max_distance: float = 0.5
) -> dict:
    """Frames of predictions and GT (P_f, 14, 3) -> metrics dict (metres; PCP in [0, 1]).

    Keys: mpjpe, mpjpe_per_joint, pcp (avg over parts), pcp_per_part, n_gt, n_pred, missed,
    false, missing_joints (GT joints of matched people the prediction lacks), persons (rows:
    frame, gt, pred, mpjpe, pcp)."""
    if len(preds) != len(gts):
        raise ValueError(f"evaluate: {len(preds)} prediction frames but {len(gts)} GT frames")
    errs, limbs, persons = [], [], []
    n_gt = n_pred = missed = false = missing = 0
    for f, (pred, gt) in enumerate(zip(preds, gts)):
        P_, G = as_array(pred), np.asarray(gt, dtype=np.float64).reshape(-1, 14, 3)
        m = match(P_, G, max_distance)
        n_gt, n_pred = n_gt + len(G), n_pred + len(P_)
        missed, false = missed + len(m.missed), false + len(m.false)
        for p, g in m.pairs:
            e = joint_errors(P_[p], G[g])
            errs.append(e)
            missing += int((np.isfinite(G[g]).all(-1) & ~np.isfinite(P_[p]).all(-1)).sum())
            lc = limb_correct(P_[p], G[g])
            limbs.append(lc)
            persons.append(
                {
                    "frame": f,
                    "gt": g,
                    "pred": p,
                    "mpjpe": mpjpe(P_[p], G[g]),
                    "pcp": float(np.nanmean(lc)) if np.isfinite(lc).any() else np.nan,
                }
            )
        for g in m.missed:
            lc = np.where(np.isfinite(limb_correct(G[g], G[g])), 0.0, np.nan)
            limbs.append(lc)
            persons.append({"frame": f, "gt": g, "pred": -1, "mpjpe": float("nan"), "pcp": 0.0})
    E = np.array(errs).reshape(-1, 14)
    Lc = np.array(limbs).reshape(-1, len(CMU14_LIMBS))
    per_part = {}
    for part, ls in PCP_PARTS.items():
        v = Lc[:, list(ls)]
        per_part[part] = float(np.nanmean(v)) if np.isfinite(v).any() else float("nan")
    with np.errstate(all="ignore"):
        per_joint = {
            name: float(np.nanmean(E[:, j])) if np.isfinite(E[:, j]).any() else float("nan")
            for j, name in enumerate(CMU14_JOINTS)
        }
    return {
        "mpjpe": float(np.nanmean(E)) if np.isfinite(E).any() else float("nan"),
        "mpjpe_per_joint": per_joint,
        "pcp": float(np.nanmean(list(per_part.values()))) if per_part else float("nan"),
        "pcp_per_part": per_part,
        "n_gt": n_gt,
        "n_pred": n_pred,
        "missed": missed,
        "false": false,
        "missing_joints": missing,
        "persons": persons,
    }


def format_report(result: dict) -> str:
    """The per-part / per-joint tables of `evaluate` as text (cm and %)."""
    lines = [
        f"MPJPE {100 * result['mpjpe']:.2f} cm (mean Euclidean per joint) | PCP "
        f"{100 * result['pcp']:.1f}% | GT {result['n_gt']} pred {result['n_pred']} "
        f"missed {result['missed']} false {result['false']} "
        f"missing joints {result['missing_joints']}",
        "PCP per part: " + "  ".join(f"{k} {100 * v:.1f}%" for k, v in result["pcp_per_part"].items()),
        "MPJPE per joint (cm): "
        + "  ".join(f"{k} {100 * v:.2f}" for k, v in result["mpjpe_per_joint"].items()),
    ]
    return "\n".join(lines)
