"""Figures the cell measures in the world (poses are Drake ``RigidTransform``s): pose errors between a box as planned (or estimated)
and the carton as it really lies, and their distribution."""
from __future__ import annotations

import numpy as np

FOOTPRINT_MATCH_M = 0.015  # sides within this are the same side (cell rounding, clearance)


def pose_error(size_a, X_a, size_b, X_b) -> tuple[float, float]:
    """``(centre distance mm, rotation deg)`` between box a and box b (sizes along their own axes).

    A box looks the same turned by 180 deg about z (and by 90 deg when its footprint is square),
    so the angle is the smallest over the quarter turns of b that map its footprint onto a's.
    """
    from pydrake.math import RotationMatrix

    a, b = np.asarray(size_a, float), np.asarray(size_b, float)
    dist_mm = 1e3 * float(np.linalg.norm(X_a.translation() - X_b.translation()))
    R_a = X_a.rotation()
    best = None
    for k in range(4):
        fb = b[[1, 0]] if k % 2 else b[:2]
        if np.max(np.abs(fb - a[:2])) > FOOTPRINT_MATCH_M:
            continue
        R = R_a.inverse() @ X_b.rotation() @ RotationMatrix.MakeZRotation(k * np.pi / 2)
        angle = float(np.degrees(R.ToAngleAxis().angle()))
        best = angle if best is None else min(best, angle)
    if best is None:
        raise ValueError(f"footprints {a[:2].round(4).tolist()} and {b[:2].round(4).tolist()} are not the same box")
    return dist_mm, best


def distribution(values) -> dict:
    """``{"median", "p95", "max"}`` of ``values`` (zeros when empty), rounded for the summary."""
    v = np.asarray(list(values), float)
    if len(v) == 0:
        return {"median": 0.0, "p95": 0.0, "max": 0.0}
    return {"median": round(float(np.median(v)), 3), "p95": round(float(np.percentile(v, 95)), 3),
            "max": round(float(v.max()), 3)}
