"""labdrone.data: data files shipped with LabDrone (no download at run time).

`face/` holds the 3D face models (CANDIDE-3 and the 68-landmark mean shape) and their sources
(`face/SOURCES.md`). Read them through `data_path`, which works from a checkout and from an
installed wheel alike.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["data_path"]

_ROOT = Path(__file__).resolve().parent


def data_path(relative: str) -> Path:
    """The path of the shipped data file ``relative`` (e.g. ``"face/candide3.wfm"``).

    Raises FileNotFoundError naming the file and what is shipped when it does not exist.
    """
    path = _ROOT / relative
    if not path.is_file():
        shipped = sorted(str(p.relative_to(_ROOT)) for p in _ROOT.rglob("*") if p.is_file()
                         and p.suffix != ".py" and "__pycache__" not in p.parts)
        raise FileNotFoundError(f"labdrone.data: no data file {relative!r}; shipped: {shipped}")
    return path
