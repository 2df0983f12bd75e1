"""Procedural asset library of the benchmark: VIMA-Bench's shapes and textures (§4), built locally.

``shapes`` and ``textures`` are the encyclopedias (names, sizes, symmetries, colours, named sets); ``meshes``
turns a shape and a size into visual and collision geometry on disk.
"""

from midas.bench.assets.meshes import Geometry, build_geometry, cache_dir
from midas.bench.assets.shapes import SHAPES, ShapeSpec, get_shape
from midas.bench.assets.textures import BASE_ORDER, TEXTURES, TextureSpec, get_texture, texture_file

__all__ = [
    "BASE_ORDER",
    "SHAPES",
    "TEXTURES",
    "Geometry",
    "ShapeSpec",
    "TextureSpec",
    "build_geometry",
    "cache_dir",
    "get_shape",
    "get_texture",
    "texture_file",
]
