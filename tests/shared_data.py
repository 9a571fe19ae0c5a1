"""Where the workplace's shared test data lives: $SKYRELAY_SHARED_DATA, ../shared/data next
to the checkout, or /work/shared/data. Tests read it in place and never copy it."""

from __future__ import annotations

import os
from pathlib import Path

_ROOT = Path(__file__).resolve().parents[1]


def shared_data() -> Path:
    candidates = [Path(p) for p in [os.environ.get("SKYRELAY_SHARED_DATA")] if p]
    candidates += [_ROOT.parent / "shared" / "data", Path("/work/shared/data")]
    return next((c for c in candidates if c.is_dir()), candidates[0])
