"""MuJoCo models shipped with na-control (package data)."""
from pathlib import Path

ASSETS_DIR = Path(__file__).resolve().parent


def asset_path(name: str) -> str:
    """Absolute path of the shipped model file ``name`` (e.g. ``"leg.xml"``)."""
    path = ASSETS_DIR / name
    if not path.is_file():
        raise FileNotFoundError(f"no asset named {name!r} in {ASSETS_DIR}")
    return str(path)
