"""Models shipped with qpjax (MJCF, no downloads; primitive geoms except one small
inline mesh on ``servo_arm``)."""

from pathlib import Path

import mujoco

from qpjax.errors import ModelError

MODELS = Path(__file__).resolve().parent
NAMES = tuple(sorted(p.stem for p in MODELS.glob("*.xml")))


def path(name: str) -> Path:
    """Path of a shipped model's MJCF file."""
    if name not in NAMES:
        raise ModelError(f"unknown model {name!r}; shipped models: {', '.join(NAMES)}")
    return MODELS / f"{name}.xml"


def load(name: str) -> mujoco.MjModel:
    """Load a shipped model: ``"panda"`` (7-DoF arm), ``"arm3"`` (3-joint arm),
    ``"servo_arm"`` (4 joints as public models come: a continuous joint,
    position servos, implicit integrator, a mesh), ``"rov8"``, ``"azimuth_auv"``."""
    return mujoco.MjModel.from_xml_path(str(path(name)))


def panda() -> mujoco.MjModel:
    return load("panda")


def arm3() -> mujoco.MjModel:
    return load("arm3")


def servo_arm() -> mujoco.MjModel:
    return load("servo_arm")
