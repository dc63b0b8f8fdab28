"""The built-in library beside the paper's objects: sizes and contact coverage per category."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from graff.objects.asset import ObjectAsset, affordance_offset, rest_extents
from graff.objects.builtin import CATEGORIES, PAPER_EXTENTS_CM, make_builtin
from graff.objects.contactdb import contactdb_names, default_contactdb_root, load_contactdb


def compare_with_paper(contactdb_root: str | Path | None = None) -> dict[str, dict]:
    """Per built-in category: the paper's extents (cm, None for novel categories), the
    typical instance's and seed 0's extents at rest, seed 0's contact coverage and the plan
    distance from its centre of mass to its affordance centroid and, where
    the ContactDB folder has the category, the real object's extents and coverage."""
    root = Path(contactdb_root) if contactdb_root else default_contactdb_root()
    real = set(contactdb_names(root)) if root is not None and root.is_dir() else set()
    rows: dict[str, dict] = {}
    for name, spec in CATEGORIES.items():
        typical = np.vstack([part.mesh.vertices for part in spec.design(spec.typical())])
        asset = make_builtin(name, 0)
        row = {
            "split": spec.split,
            "paper_extents_cm": PAPER_EXTENTS_CM.get(name),
            "typical_extents_cm": _cm(rest_extents(typical)),
            "seed0_extents_cm": _cm(asset.rest_extents),
            "coverage": round(asset.coverage, 3),
            "affordance_offset_cm": round(100 * _lever_arm(asset), 1),
            "contactdb_coverage": None,
        }
        if name in real:
            scan = load_contactdb(name, root)
            row["contactdb_extents_cm"] = _cm(scan.rest_extents)
            row["contactdb_coverage"] = round(scan.coverage, 3)
        rows[name] = row
    return rows


def format_row(row: dict) -> tuple[str, str, str, str]:
    """A :func:`compare_with_paper` row as text: paper extents, typical extents, coverage and
    ContactDB coverage ("-" where missing)."""
    paper = " x ".join(f"{e:.1f}" for e in row.get("paper_extents_cm") or ()) or "-"
    typical = " x ".join(f"{e:.1f}" for e in row["typical_extents_cm"])
    real = row.get("contactdb_coverage")
    return paper, typical, f"{row['coverage']:.2f}", "-" if real is None else f"{real:.2f}"


def _lever_arm(asset: ObjectAsset) -> float:
    """Plan distance (m) from the centre of mass to the affordance centroid (0 without one)."""
    offset = affordance_offset(asset)
    return 0.0 if offset is None else float(np.linalg.norm(offset))


def _cm(extents: np.ndarray) -> list[float]:
    return [round(100 * float(e), 1) for e in extents]
