"""The depth-source interface: a frame in, a metric depth map out (0 = unknown), and the source spec syntax.

A source is named on the command line by a *spec*::

    NAME[:ARG][?KEY=VALUE[&KEY=VALUE...]]

e.g. ``sgbm``, ``sgbm?mode=hh``, ``ipbasic?method=multiscale``, ``external:/maps/psmnet?kind=disparity``.
``NAME`` picks the class from :data:`depthseg.depth.registry.SOURCES`; ``ARG`` and the options go to its
:meth:`DepthSource.from_spec`. Unknown option keys are refused, naming the valid ones.

Sources that build on other sources (SCADC fuses a stereo map with a lidar-completion map) list the output
folders they read in :attr:`DepthSource.requires`; :func:`depthseg.depth.generate.write_depth_maps` checks that
``OUT/depth/<name>/<id>.png`` exists for each of them and loads them into :attr:`Frame.inputs`. A source that
reads some folders for some frames only (``pick``) requires none and checks them itself in :meth:`DepthSource.bind`
and :meth:`DepthSource.plan`.

A source computes one frame at a time (:meth:`DepthSource.compute`) unless it sets a
:attr:`DepthSource.batch_size` above 1 and implements :meth:`DepthSource.compute_batch` (the network sources
``psmnet`` and ``ssdc``: one forward for several frames); :func:`depthseg.depth.generate.write_depth_maps` hands it
that many frames at a time.
"""

from __future__ import annotations

import re
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, TypeVar

import numpy as np

from depthseg.depth.frame import Frame
from depthseg.errors import DepthsegError

T = TypeVar("T")

FOLDER_NAME = re.compile(r"[A-Za-z0-9._-]+")


def check_folder_name(name: str, what: str = "--name") -> str:
    """``name`` if it can name a folder under ``OUT/depth/``: ``[A-Za-z0-9._-]+``, not ``.`` or ``..``.

    Raises:
        DepthsegError: any other name (a path separator or ``..`` would put the maps outside the dataset).
    """
    if not FOLDER_NAME.fullmatch(name) or name in (".", ".."):
        raise DepthsegError(f"{what} {name!r}: use only letters, digits, '.', '_' and '-' (and not '.' or '..')")
    return name


@dataclass(frozen=True)
class SourceSpec:
    """A parsed source spec: ``NAME[:ARG][?KEY=VALUE&...]``."""

    name: str
    arg: str | None
    options: dict[str, str]
    text: str

    @classmethod
    def parse(cls, text: str) -> SourceSpec:
        base, _, query = text.partition("?")
        name, sep, arg = base.partition(":")
        options: dict[str, str] = {}
        for item in filter(None, query.split("&")):
            key, eq, value = item.partition("=")
            if not eq or not key:
                raise DepthsegError(f"source {text!r}: option {item!r} is not KEY=VALUE")
            if key in options:
                raise DepthsegError(f"source {text!r}: option {key!r} given twice")
            options[key] = value
        if not name:
            raise DepthsegError(f"source {text!r}: no source name")
        return cls(name=name, arg=arg if sep else None, options=options, text=text)


class Options:
    """Typed access to a spec's options that refuses keys nobody read (call :meth:`done` last)."""

    def __init__(self, spec: SourceSpec) -> None:
        self.spec = spec
        self._left = dict(spec.options)
        self._known: list[str] = []

    def get(self, key: str, default: T, convert: Callable[[str], T] | None = None,
            choices: tuple[T, ...] | None = None) -> T:
        self._known.append(key)
        if key not in self._left:
            return default
        raw = self._left.pop(key)
        conv = convert or type(default)
        try:
            value = conv(raw)
        except ValueError:
            raise DepthsegError(f"source {self.spec.text!r}: option {key}={raw!r} is not a valid "
                                f"{getattr(conv, '__name__', 'value')}") from None
        if choices is not None and value not in choices:
            raise DepthsegError(f"source {self.spec.text!r}: option {key}={raw!r} must be one of "
                                f"{', '.join(map(str, choices))}")
        return value

    def done(self) -> None:
        if self._left:
            valid = ", ".join(self._known) or "none"
            raise DepthsegError(f"source {self.spec.text!r}: unknown option(s) {', '.join(self._left)} "
                                f"(valid: {valid})")


def parse_bool(text: str) -> bool:
    """``1/true/yes/on`` or ``0/false/no/off`` (any case)."""
    low = text.lower()
    if low in ("1", "true", "yes", "on"):
        return True
    if low in ("0", "false", "no", "off"):
        return False
    raise ValueError(text)


parse_bool.__name__ = "boolean"


class DepthSource(ABC):
    """A producer of metric depth maps, one frame at a time.

    Subclasses set :attr:`kind` (their registry name), implement :meth:`from_spec` and :meth:`compute`, and may
    set :attr:`requires` (names of other sources' output folders the frame must carry in ``frame.inputs``).
    Instances must be picklable (plain attributes): ``--workers`` sends them to worker processes.
    """

    kind: ClassVar[str]
    requires: tuple[str, ...] = ()

    @classmethod
    @abstractmethod
    def from_spec(cls, spec: SourceSpec) -> DepthSource:
        """Build the source from a parsed spec (ARG and options); raise DepthsegError on a bad one."""

    @property
    @abstractmethod
    def name(self) -> str:
        """Output folder name under ``OUT/depth/``; distinct settings give distinct names."""

    @property
    def needs_right_image(self) -> bool:
        """Whether :meth:`compute` reads ``frame.rgb_right``."""
        return False

    @property
    def needs_lidar(self) -> bool:
        """Whether :meth:`compute` reads ``frame.sparse_depth``."""
        return False

    @abstractmethod
    def compute(self, frame: Frame) -> np.ndarray:
        """Depth of the frame's left camera.

        Returns:
            ``[H, W] float32`` metres, 0 where the source has no estimate.
        """

    def config(self) -> dict[str, Any]:
        """The settings that produced the maps, for provenance (JSON-ready)."""
        return {"kind": self.kind}

    def bind(self, layout: Any) -> None:
        """Read what the source needs of the whole dataset before the first frame (the shuffle control: its
        splits and drives); called by :func:`depthseg.depth.generate.write_depth_maps`. Nothing by default."""
        return None

    def plan(self, layout: Any, frame_ids: Sequence[str]) -> None:
        """Check what the frames about to be computed need, and record it, before the first of them (``pick``:
        that one of its folders holds each frame's map, and which); called by
        :func:`depthseg.depth.generate.write_depth_maps` in its own process after the folder's ``source.json`` is
        in place, with the frames whose maps it will write. Nothing by default."""
        return None

    def write_extras(self, layout: Any, frame_id: str) -> None:
        """Write side outputs of the frame just computed (SCADC: its confidence map); nothing by default."""
        return None

    @property
    def batch_size(self) -> int:
        """How many frames one :meth:`compute_batch` call takes (1: frame by frame; network sources batch)."""
        return 1

    def compute_batch(self, frames: Sequence[Frame]) -> list[np.ndarray]:
        """Depth of several frames, each as :meth:`compute` returns it; by default one :meth:`compute` a frame.
        A network source overrides it to run them as one batch."""
        return [self.compute(f) for f in frames]

    def __call__(self, frame: Frame) -> np.ndarray:
        return self.run_batch([frame])[0]

    def run_batch(self, frames: Sequence[Frame]) -> list[np.ndarray]:
        """:meth:`compute_batch` with the inputs checked first and each output checked (size) and cleaned
        (non-finite and non-positive values become 0)."""
        for frame in frames:
            if self.needs_right_image and frame.rgb_right is None:
                raise DepthsegError(f"frame {frame.frame_id}: source {self.name!r} needs image_3 (right image)")
            if self.needs_lidar and frame.sparse_depth is None:
                raise DepthsegError(f"frame {frame.frame_id}: source {self.name!r} needs velodyne_raw")
        out = []
        for frame, depth in zip(frames, self.compute_batch(frames), strict=True):
            depth = np.asarray(depth, dtype=np.float32)
            if depth.shape != frame.shape:
                raise DepthsegError(f"frame {frame.frame_id}: source {self.name!r} returned shape {depth.shape}, "
                                    f"expected {frame.shape}")
            out.append(np.where(np.isfinite(depth) & (depth > 0), depth, np.float32(0)))
        return out


def option_suffix(defaults: dict[str, Any], values: dict[str, Any]) -> str:
    """``-key-value`` for every setting that differs from its default, in a stable order (folder names)."""
    parts = [f"{k}-{values[k]}".lower() for k in defaults if values[k] != defaults[k]]
    return "".join("-" + p for p in parts)
