"""The registry of depth sources: spec name -> class, filled by explicit imports.

To add a source (e.g. ``scadc``), import its class here and add one entry; its ``requires`` names the folders of
the maps it fuses.
"""

from __future__ import annotations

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


def register(cls: type[DepthSource]) -> type[DepthSource]:
    """Add a source class under its ``kind``; a second class with the same name is refused."""
    if cls.kind in SOURCES:
        raise ValueError(f"depth source {cls.kind!r} registered twice ({SOURCES[cls.kind]} and {cls})")
    SOURCES[cls.kind] = cls
    return cls


for _cls in (SGBMSource, IPBasicSource, ExternalSource, ScadcSource, ShuffledSource, PickSource, PSMNetSource,
             SSDCSource):
    register(_cls)


def build_source(spec: str) -> DepthSource:
    """Build a source from its spec, e.g. ``"sgbm"``, ``"ipbasic?method=multiscale"``, ``"external:DIR"``.

    Raises:
        DepthsegError: unknown name (the message lists the valid ones) or bad options.
    """
    parsed = SourceSpec.parse(spec)
    if parsed.name not in SOURCES:
        raise DepthsegError(f"unknown depth source {parsed.name!r}; valid: {', '.join(sorted(SOURCES))} "
                            f"(external as external:DIR, shuffle as shuffle:FOLDER, pick as pick:FOLDER,FOLDER, "
                            f"psmnet as psmnet?checkpoint=PATH, ssdc as ssdc?checkpoint=PATH)")
    return SOURCES[parsed.name].from_spec(parsed)
