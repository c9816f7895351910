"""Where the committed data files (``assets/``: paper layout, target texture) are found.

The one place that locates them. In a source checkout they are the repository's top-level
``assets/`` folder; an installed wheel ships the same files as package data in
``controllers/_assets/`` (``[tool.hatch.build.targets.wheel.force-include]`` in
pyproject.toml), found with :mod:`importlib.resources`. Pure standard library: no MuJoCo.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from controllers.errors import ConfigurationError

#: Folder of the assets inside the installed ``controllers`` package (see pyproject.toml).
PACKAGE_ASSETS = "_assets"
#: The repository's folder, used when running from a source checkout.
_CHECKOUT_ASSETS = Path(__file__).resolve().parent.parent / "assets"


def assets_dir() -> Path:
    """The folder holding the assets: the installed package data, else the checkout's
    ``assets/``. Raises ConfigurationError when neither exists (or the package is zipped)."""
    packaged = resources.files("controllers").joinpath(PACKAGE_ASSETS)
    if packaged.is_dir():
        if not isinstance(packaged, Path):
            raise ConfigurationError(
                f"controllers is installed in a form whose assets are not plain files ({packaged})"
            )
        return packaged
    if _CHECKOUT_ASSETS.is_dir():
        return _CHECKOUT_ASSETS
    raise ConfigurationError(
        f"no assets folder: neither controllers/{PACKAGE_ASSETS} (installed package) nor "
        f"{_CHECKOUT_ASSETS} (source checkout) exists"
    )


def asset_path(name: str) -> Path:
    """Path of the asset file ``name`` (e.g. ``"paper_layout.json"``); it may not exist yet."""
    return assets_dir() / name
