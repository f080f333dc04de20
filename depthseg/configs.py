"""The configs shipped with depthseg, found the same way in a checkout and in an installed package.

The repository's top-level ``configs/`` folder is the one users read and edit; ``depthseg/_configs`` is a link to
it (``../configs``), listed as package data in ``pyproject.toml``, so a wheel (``pip install .``) carries a copy of
the files there and an editable install or a checkout reads ``configs/`` itself. :func:`configs_dir` is the one
place that locates them (``depthseg demo``'s training configs, ``depthseg run``'s stage configs).
"""

from __future__ import annotations

from pathlib import Path

from depthseg.errors import DepthsegError

_PACKAGED = Path(__file__).parent / "_configs"


def configs_dir() -> Path:
    """The folder of the shipped configs: the checkout's ``configs/`` (the link resolved), or the installed copy.

    Raises:
        DepthsegError: the folder is missing (a package built without its package data).
    """
    path = _PACKAGED.resolve()
    if not path.is_dir():
        raise DepthsegError(f"{_PACKAGED}: the shipped configs are missing (reinstall depthseg, or in a checkout "
                            f"restore the link depthseg/_configs -> ../configs)")
    return path


def shipped_config(name: str) -> Path:
    """The shipped config ``name`` (e.g. ``scadc_synth.yaml``).

    Raises:
        DepthsegError: no such shipped config (the message lists them).
    """
    path = configs_dir() / name
    if not path.is_file():
        names = ", ".join(sorted(p.name for p in configs_dir().glob("*.yaml")))
        raise DepthsegError(f"{path}: no shipped config {name!r} (shipped: {names})")
    return path
