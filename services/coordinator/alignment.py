"""When is the visual servo done? A decision on perception/marker.

Perception publishes ``aligned`` (its own pixel and area tolerances, see
docs/perception.md) when it has them; otherwise the commanded servo twist is
used: the IBVS twist is proportional to the image error, so a twist below
``TWIST_ALIGNED`` means the error is inside the servo's dead band.
"""

from __future__ import annotations

import numpy as np

TWIST_ALIGNED = 0.004  # m/s


class MarkerAlignment:
    def aligned(self, marker: dict | None, obj) -> bool:
        if marker is None or obj is None or not marker.get("visible"):
            return False
        if "aligned" in marker:
            return bool(marker["aligned"])
        return float(np.linalg.norm(marker["twist"])) < TWIST_ALIGNED
