"""Layouts and maps: layout files parsed and compiled, the four value processes, and the map
generator (one layout and one seed give one map)."""

from __future__ import annotations

from benchmark.maps.generator import Map, generate_map, generate_maps
from benchmark.maps.layouts import (
    BUILTIN_LAYOUTS,
    LAYOUT_GROUPS,
    LAYOUT_NAMES,
    V1_LAYOUTS,
    VERSIONS,
    Board,
    Layout,
    LayoutError,
    format_layout,
    load_layout,
    parse_layout,
    split_key,
    version_layouts,
)
from benchmark.maps.values import PROCESSES, quantise

__all__ = [
    "BUILTIN_LAYOUTS",
    "LAYOUT_GROUPS",
    "LAYOUT_NAMES",
    "PROCESSES",
    "V1_LAYOUTS",
    "VERSIONS",
    "Board",
    "Layout",
    "LayoutError",
    "Map",
    "format_layout",
    "generate_map",
    "generate_maps",
    "load_layout",
    "parse_layout",
    "quantise",
    "split_key",
    "version_layouts",
]
