"""The depth-source interface: a frame in, a metric depth map out (0 = unknown), and a parsed source spec.

A source is named on the command line by a *spec*, ``NAME[:ITEM,ITEM...]`` with ``KEY=VALUE`` items (the grammar
and its parser: :mod:`depthseg.depth.registry`), e.g. ``sgbm``, ``sgbm:mode=hh``, ``ipbasic:method=multiscale``,
``external:/maps/psmnet,kind=disparity``. ``NAME`` picks the class from :data:`depthseg.depth.registry.SOURCES`;
its :meth:`DepthSource.from_spec` reads the options through :class:`Options`, which refuses unknown keys,
naming the valid ones.

Building a source reads no file: a source checks what it needs on disk (an external folder, a checkpoint) in
:meth:`DepthSource.bind`, so its folder name (:attr:`DepthSource.name`) is known before any input exists
(``depthseg run --plan``).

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

import dataclasses
import re
import typing
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, TypeVar

import numpy as np

from depthseg.depth.frame import Frame
from depthseg.errors import DepthsegError

T = TypeVar("T")

FOLDER_NAME = re.compile(r"[A-Za-z0-9._-]+")
_REQUIRED = object()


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
    """A parsed source spec (:func:`depthseg.depth.registry.parse_spec` writes it).

    Attributes:
        name: the source's registry name.
        params: ``(key, value)`` pairs in the order given: a bare value keyed by the source's :attr:`DepthSource.main`
            option, ``--source-arg`` pairs after the spec's own; a key repeats only for a list option.
        text: the spec as the user wrote it (for messages).
    """

    name: str
    params: tuple[tuple[str, str], ...]
    text: str


class Options:
    """Typed access to a spec's options that refuses keys nobody read (call :meth:`done` last, or use :meth:`fill`).

    A key given twice is refused, except for a list option (:meth:`get_list`).
    """

    #: the ``default`` of :meth:`get` for an option that must be given
    REQUIRED: ClassVar[Any] = _REQUIRED

    def __init__(self, spec: SourceSpec) -> None:
        self.spec = spec
        self._left: dict[str, list[str]] = {}
        for key, value in spec.params:
            self._left.setdefault(key, []).append(value)
        self._known: list[str] = []

    def _error(self, message: str) -> DepthsegError:
        return DepthsegError(f"source {self.spec.text!r}: {message}")

    def get(self, key: str, default: T, convert: Callable[[str], T] | None = None,
            choices: tuple[T, ...] | None = None) -> T:
        """The option ``key`` converted (by ``convert``, else the default's type), or ``default`` when absent.

        Pass ``default=Options.REQUIRED`` (with ``convert``) for an option that must be given.
        """
        self._known.append(key)
        if key not in self._left:
            if default is _REQUIRED:
                raise self._error(f"give {key}=...")
            return default
        values = self._left.pop(key)
        if len(values) > 1:
            raise self._error(f"option {key!r} given twice")
        return self._convert(key, values[0], convert or type(default), choices)

    def get_list(self, key: str, convert: Callable[[str], T] = str) -> list[T]:
        """Every value of the list option ``key`` (``key=A,key=B``, or bare values of the main option), in order."""
        self._known.append(key)
        return [self._convert(key, v, convert, None) for v in self._left.pop(key, [])]

    def _convert(self, key: str, raw: str, conv: Callable[[str], T], choices: tuple[T, ...] | None) -> T:
        try:
            value = conv(raw)
        except ValueError:
            raise self._error(f"option {key}={raw!r} is not a valid {getattr(conv, '__name__', 'value')}") from None
        if choices is not None and value not in choices:
            raise self._error(f"option {key}={raw!r} must be one of {', '.join(map(str, choices))}")
        return value

    def fill(self, params: type[T], choices: dict[str, tuple[Any, ...]] | None = None) -> T:
        """The frozen dataclass ``params`` filled from the spec, one option a field, then :meth:`done`.

        A field's type converts its option (``str``, ``int``, ``float``; ``bool`` as :func:`parse_bool`;
        ``tuple[str, ...]`` a list option); a field without a default is a required option; ``choices`` maps a
        field to its allowed values. A source with key=value options is then built in one line::

            @classmethod
            def from_spec(cls, spec):
                return cls(Options(spec).fill(MyParams, choices={"mode": MODES}))
        """
        hints = typing.get_type_hints(params)
        values: dict[str, Any] = {}
        for f in dataclasses.fields(params):
            tp = hints[f.name]
            if typing.get_origin(tp) is tuple:
                given = self.get_list(f.name, typing.get_args(tp)[0])
                if given:
                    values[f.name] = tuple(given)
                elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                    raise self._error(f"give {f.name}=...")
                continue
            default = f.default if f.default is not dataclasses.MISSING else _REQUIRED
            conv = parse_bool if tp is bool else tp
            values[f.name] = self.get(f.name, default, conv, (choices or {}).get(f.name))
        self.done()
        return params(**values)

    def done(self) -> None:
        """Refuse the options no :meth:`get` asked for, naming the valid ones."""
        if self._left:
            valid = ", ".join(self._known) or "none"
            raise self._error(f"unknown option(s) {', '.join(self._left)} (valid: {valid})")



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
    set :attr:`main` (the option a bare spec value stands for) and :attr:`requires` (names of other sources'
    output folders the frame must carry in ``frame.inputs``). Instances must be picklable (plain attributes):
    ``--workers`` sends them to worker processes.
    """

    kind: ClassVar[str]
    #: the option a bare value of the spec gives (``external:DIR`` is ``external:dir=DIR``); None: options only
    main: ClassVar[str | None] = None
    requires: tuple[str, ...] = ()

    @classmethod
    @abstractmethod
    def from_spec(cls, spec: SourceSpec) -> DepthSource:
        """Build the source from a parsed spec (read its options with :class:`Options`); raise DepthsegError on a
        bad one. Read no file here (see the module doc): check inputs in :meth:`bind`."""

    @property
    @abstractmethod
    def name(self) -> str:
        """Output folder name under ``OUT/depth/``; distinct settings give distinct names. Known from the spec
        alone: no file is read to name the folder."""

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
        """Check and read what the source needs before the first frame (an external folder, a checkpoint; the
        shuffle control: the dataset's splits and drives); called by
        :func:`depthseg.depth.generate.write_depth_maps` before it looks at :attr:`requires`. Nothing by default.

        Raises:
            DepthsegError: a missing or unreadable input, naming the file.
        """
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
