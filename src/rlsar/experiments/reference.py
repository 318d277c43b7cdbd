"""Reference tags in operation: every session's error and region coverage on surveyed tags.

A site that surveyed some tags (``[site] reference_tags``, a ``scene.json``) learns after
every session whether its region is still honest: how many reference tags were located,
how many of their regions held the surveyed position, and their mean error. Coverage
below ``[site] reference_min_coverage`` means the site has changed since it was
calibrated (racks moved, the antenna remounted): survey and ``rlsar calibrate site`` again.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rlsar.config import Settings
from rlsar.errors import ConfigError, InputDataError
from rlsar.records import read_scene
from rlsar.sar.estimate import TagEstimate


def reference_truth(settings: Settings) -> dict[str, tuple[float, float, float]]:
    """The surveyed positions [m] of ``[site] reference_tags``; none when it is not set."""
    path = settings.site.reference_tags
    if not path:
        return {}
    if not Path(path).exists():
        raise ConfigError(f"site.reference_tags: {path}: not found (a scene.json of the site's "
                          f"surveyed tags)")
    try:
        return {t.epc: (t.x, t.y, t.z) for t in read_scene(path).tags}
    except InputDataError as exc:
        raise ConfigError(f"site.reference_tags: {exc}") from None


def reference_report(estimates: Sequence[TagEstimate],
                     truth: dict[str, tuple[float, float, float]]) -> dict[str, Any] | None:
    """The reference tags' summary for the JSON: surveyed, located, held, coverage, mean error."""
    if not truth:
        return None
    located = [e for e in estimates if e.epc in truth and e.position is not None]
    errors = [np.subtract(e.position, truth[e.epc]) for e in located]
    held = sum(bool(np.all(np.abs(err) <= np.asarray(e.region) / 2 + 1e-12))
               for e, err in zip(located, errors, strict=True))
    return {"surveyed": len(truth), "located": len(located), "held": held,
            "coverage": round(held / len(located), 4) if located else None,
            "mean_error_m": round(float(np.mean([np.linalg.norm(v) for v in errors])), 4)
            if errors else None}


def reference_lines(report: dict[str, Any] | None, min_coverage: float) -> list[str]:
    """The stderr line of a session's reference tags, and the warning when they are not held."""
    if report is None:
        return []
    if not report["located"]:
        return [f"rlsar: warning: reference tags: none of {report['surveyed']} located: is the "
                f"site.reference_tags file of this track?"]
    lines = [f"rlsar: reference tags: {report['located']} of {report['surveyed']} located, the "
             f"region held {report['held']} ({report['coverage']:.0%}), mean error "
             f"{report['mean_error_m']:.3f} m"]
    if report["coverage"] < min_coverage:
        lines.append(f"rlsar: warning: the region held {report['coverage']:.0%} of the reference "
                     f"tags, below site.reference_min_coverage = {min_coverage:g}: the site has "
                     f"changed since it was calibrated; survey it and run rlsar calibrate site again")
    return lines
