"""The registry of depth sources (spec name -> class, filled by explicit imports) and the one parser of source specs.

Spec grammar (``depthseg depth --source SPEC``; ``stages.stereo`` / ``stages.lidar`` of ``configs/kitti.yaml``)::

    SPEC  := NAME [ ":" ITEM ( "," ITEM )* ]
    ITEM  := KEY "=" VALUE  |  VALUE
    NAME  := a registered source: [a-z][a-z0-9_-]*
    KEY   := [a-z][a-z0-9_]*
    VALUE := any characters but ","; a bare VALUE (no KEY) holds no "=" either

e.g. ``sgbm``, ``sgbm:mode=hh,fill=background``, ``scadc:checkpoint=runs/s/last.pt,stereo=psmnet``,
``psmnet:checkpoint=weights/pretrained_model_KITTI2015.tar,batch=2``,
``external:psmnet_out,kind=disparity``, ``shuffle:scadc,seed=1``, ``pick:scadc-fold0,scadc-fold1,scadc,name=xfit``.
None of ``: , = . / _ -`` is special to bash or zsh, so a spec needs no quotes (a path with spaces or shell
characters is quoted as any path is). Rules:

* The first ``:`` ends the name (``external:C:/maps`` reads the folder ``C:/maps``).

* Bare VALUEs come first and give the source's main option (:attr:`DepthSource.main`): ``external:DIR`` is
  ``external:dir=DIR``, ``shuffle:FOLDER`` is ``shuffle:folder=FOLDER``, and each of ``pick:A,B`` adds to its list
  option ``from`` (``pick:from=A,from=B``). Sources without a main option take KEY=VALUE items only.
* The first ``=`` of an item ends its key: ``external:dir=/maps/a=b`` reads the folder ``/maps/a=b``. Spaces around
  an item are dropped. A key may repeat only for a list option (``pick``'s ``from``).
* A value holding ``,`` (or spaces at its ends) cannot be written in a spec: give it with
  ``depthseg depth --source-arg KEY=VALUE`` (repeatable, taken verbatim, after the spec's own items), e.g.
  ``--source external --source-arg dir=/maps/a,b``. :func:`source_argv` writes a command's arguments that way.
* The old ``NAME[:ARG]?KEY=VALUE&...`` form (a spec whose first ``?`` comes before ``KEY=``) is refused with its
  new spelling: unquoted, the shell took its ``?`` as a glob and its ``&`` as the end of the command.

API: :func:`parse_spec` (text -> :class:`~depthseg.depth.source.SourceSpec`), :func:`build_source` (text -> the
source; reads no file), :func:`source_folder` (text -> its ``depth/`` folder name), :func:`format_spec` and
:func:`source_argv` (the inverse). A source class reads its options in ``from_spec`` with
:class:`~depthseg.depth.source.Options`; with a frozen dataclass of its options that is one line,
``return cls(Options(spec).fill(MyParams))``. To add a source, import its class here and add it to the tuple below.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

from depthseg.depth.external import ExternalSource
from depthseg.depth.ipbasic_source import IPBasicSource
from depthseg.depth.picked import PickSource
from depthseg.depth.psmnet_source import PSMNetSource
from depthseg.depth.scadc_source import ScadcSource
from depthseg.depth.shuffled import ShuffledSource
from depthseg.depth.source import DepthSource, SourceSpec
from depthseg.depth.ssdc_source import SSDCSource
from depthseg.depth.stereo import SGBMSource
from depthseg.errors import DepthsegError

SOURCES: dict[str, type[DepthSource]] = {}

NAME = re.compile(r"[a-z][a-z0-9_-]*")
KEY = re.compile(r"[a-z][a-z0-9_]*")
_OLD_FORM = re.compile(r"[a-z][a-z0-9_-]*(:[^?]*)?\?[a-z][a-z0-9_]*=")


def register(cls: type[DepthSource]) -> type[DepthSource]:
    """Add a source class under its ``kind``; a second class with the same name is refused."""
    if cls.kind in SOURCES:
        raise ValueError(f"depth source {cls.kind!r} registered twice ({SOURCES[cls.kind]} and {cls})")
    if not NAME.fullmatch(cls.kind) or (cls.main is not None and not KEY.fullmatch(cls.main)):
        raise ValueError(f"depth source {cls.kind!r}: name or main option {cls.main!r} outside the spec grammar")
    SOURCES[cls.kind] = cls
    return cls


for _cls in (SGBMSource, IPBasicSource, ExternalSource, ScadcSource, ShuffledSource, PickSource, PSMNetSource,
             SSDCSource):
    register(_cls)


def _new_spelling(text: str) -> str:
    """The ``NAME:ITEM,...`` spelling of an old ``NAME[:ARG]?KEY=VALUE&...`` spec."""
    base, _, query = text.partition("?")
    name, sep, arg = base.partition(":")
    items = [a for a in arg.split(",") if a] if sep else []
    return f"{name}:{','.join([*items, *filter(None, query.split('&'))])}"


def _unknown(name: str) -> DepthsegError:
    return DepthsegError(f"unknown depth source {name!r}; valid: {', '.join(sorted(SOURCES))} (their options: "
                         f"depthseg depth --help)")


def parse_spec(text: str, args: Sequence[str] = ()) -> SourceSpec:
    """Parse a spec (the grammar of the module doc) and ``--source-arg`` items ``args`` (``KEY=VALUE``, verbatim).

    Raises:
        DepthsegError: the old ``?``/``&`` form (the message shows the new spelling), an unknown source (listing the
            valid ones), an empty item, a key outside the grammar, a bare value where the source has no main option
            or after a KEY=VALUE item.
    """
    if _OLD_FORM.match(text.strip()):
        raise DepthsegError(f"source {text!r}: the NAME?KEY=VALUE&... form is gone ('?' and '&' are shell "
                            f"characters); write {_new_spelling(text.strip())}")
    name, sep, rest = text.partition(":")
    name = name.strip()
    if not name:
        raise DepthsegError(f"source {text!r}: no source name")
    if name not in SOURCES:
        raise _unknown(name)
    main = SOURCES[name].main
    params: list[tuple[str, str]] = []
    if sep:
        keyed = False
        for raw in rest.split(","):
            item = raw.strip()
            if not item:
                raise DepthsegError(f"source {text!r}: an empty item (write NAME:KEY=VALUE,KEY=VALUE)")
            key, eq, value = item.partition("=")
            if eq:
                key = key.strip()
                if not KEY.fullmatch(key):
                    raise DepthsegError(f"source {text!r}: {key!r} (in {item!r}) is not an option name; write "
                                        f"KEY=VALUE, or give a value holding ',' or '=' as --source-arg KEY=VALUE")
                params.append((key, value.strip()))
                keyed = True
            elif main is None:
                raise DepthsegError(f"source {text!r}: {item!r} is not KEY=VALUE ({name} takes options only, "
                                    f"e.g. {name}:KEY=VALUE)")
            elif keyed:
                raise DepthsegError(f"source {text!r}: the bare value {item!r} comes after a KEY=VALUE item; bare "
                                    f"values ({main}) go first, or write {main}={item}")
            else:
                params.append((main, item))
    for arg in args:
        key, eq, value = arg.partition("=")
        if not eq or not KEY.fullmatch(key):
            raise DepthsegError(f"--source-arg {arg!r}: expected KEY=VALUE with KEY in [a-z][a-z0-9_]*")
        params.append((key, value))
    return SourceSpec(name=name, params=tuple(params), text=text)


def build_source(spec: str, args: Sequence[str] = ()) -> DepthSource:
    """Build a source from its spec and ``--source-arg`` items, e.g. ``"sgbm"``, ``"ipbasic:method=multiscale"``,
    ``"external:DIR"``. Reads no file (the source checks its inputs in ``bind``).

    Raises:
        DepthsegError: see :func:`parse_spec`; an unknown or bad option (the message names the valid ones).
    """
    parsed = parse_spec(spec, args)
    return SOURCES[parsed.name].from_spec(parsed)


def source_folder(spec: str, args: Sequence[str] = ()) -> str:
    """The folder under ``depth/`` the source of ``spec`` writes, from the spec alone (no input need exist)."""
    return build_source(spec, args).name


def writable(value: str) -> bool:
    """Whether a value can be written inside a spec (no ``,``, no spaces at its ends)."""
    return "," not in value and value == value.strip()


def format_spec(source: str, /, **params: str | Sequence[str]) -> str:
    """The spec of ``source`` with ``params`` (:func:`parse_spec`'s inverse): the main option's values bare and
    first, a list as repeated items.

    Raises:
        DepthsegError: a value a spec cannot hold (see :func:`writable`; :func:`source_argv` passes those apart).
    """
    if source not in SOURCES:
        raise _unknown(source)
    main = SOURCES[source].main
    items: list[str] = []
    bare = True  # the main option's values, first, are written bare while none holds '='
    for key, value in sorted(params.items(), key=lambda kv: kv[0] != main):
        for v in [value] if isinstance(value, str) else value:
            if not writable(v):
                raise DepthsegError(f"source {source}: option {key}={v!r} cannot be written in a spec (use "
                                    f"--source-arg {key}=...)")
            bare = bare and key == main and "=" not in v
            items.append(v if bare else f"{key}={v}")
    return source + (":" + ",".join(items) if items else "")


def source_argv(source: str, /, **params: str) -> list[str]:
    """``depthseg depth`` arguments naming ``source`` with ``params``: ``--source SPEC``, and a
    ``--source-arg KEY=VALUE`` for each value a spec cannot hold (a path with a ``,``)."""
    inline = {k: v for k, v in params.items() if writable(v)}
    return ["--source", format_spec(source, **inline),
            *(a for k, v in params.items() if k not in inline for a in ("--source-arg", f"{k}={v}"))]
