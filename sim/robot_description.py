"""Where the robot comes from: the example-robot-data Panda URDF (one source of truth).

Both the MuJoCo scene (``sim``) and the Pinocchio kinematics (``controllers``) load the
same file, located here. Pure Python: importing this module does not import MuJoCo.
"""

from __future__ import annotations

import importlib.metadata
from functools import cache
from pathlib import Path

from controllers.errors import ConfigurationError

#: The seven arm joints, in kinematic order (names, never positions, are the contract).
ARM_JOINT_NAMES: tuple[str, ...] = tuple(f"panda_joint{i}" for i in range(1, 8))
#: The two finger joints (held fixed / locked).
FINGER_JOINT_NAMES: tuple[str, ...] = ("panda_finger_joint1", "panda_finger_joint2")
#: The link the wrist camera is rigidly attached to.
HAND_LINK = "panda_hand"

_SHARE = "cmeel.prefix/share"
_URDF = "example-robot-data/robots/panda_description/urdf/panda.urdf"


@cache
def share_dir() -> Path:
    """The installed ``share`` folder: the package dir for ``package://example-robot-data/...``."""
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError as exc:  # pragma: no cover
        raise ConfigurationError(
            "example-robot-data is not installed; run the project through `uv run`"
        ) from exc
    path = Path(str(dist.locate_file(_SHARE)))
    if not (path / _URDF).is_file():  # pragma: no cover
        raise ConfigurationError(f"example-robot-data has no Panda URDF at {path / _URDF}")
    return path


def panda_urdf_path() -> Path:
    """Path of the Panda URDF shipped by example-robot-data."""
    return share_dir() / _URDF


def resolve_package_uri(uri: str) -> Path:
    """``package://example-robot-data/robots/...`` → the installed file."""
    prefix = "package://"
    if not uri.startswith(prefix):
        return Path(uri)
    return share_dir() / uri[len(prefix) :]
