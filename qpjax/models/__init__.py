"""Models shipped with qpjax (MJCF, primitive geoms only, no downloads)."""

from pathlib import Path

import mujoco

MODELS = Path(__file__).resolve().parent
NAMES = tuple(sorted(p.stem for p in MODELS.glob("*.xml")))


def path(name: str) -> Path:
    """Path of a shipped model's MJCF file."""
    if name not in NAMES:
        raise ValueError(f"unknown model {name!r}; shipped models: {', '.join(NAMES)}")
    return MODELS / f"{name}.xml"


def load(name: str) -> mujoco.MjModel:
    """Load a shipped model: ``"panda"`` (7-DoF arm) or ``"arm3"`` (3-joint arm), ..."""
    return mujoco.MjModel.from_xml_path(str(path(name)))


def panda() -> mujoco.MjModel:
    return load("panda")


def arm3() -> mujoco.MjModel:
    return load("arm3")
