"""Text stand-ins for object placeholders ("the red and blue stripe letter V").

Modified FT and the text-only ablations replace an object image by words naming what the image shows; the
texture and shape names come from the asset's own obj_info, so the words match the picture (for the neutral
grey prompt images of the novel-concept tasks that is "gray", not the workspace object's texture)."""

from __future__ import annotations

from collections.abc import Mapping


def describe_object(texture: str, shape: str) -> str:
    """'the {texture} {shape}', whitespace-normalised; empty names are an error rather than a half sentence."""
    texture, shape = " ".join(str(texture).split()), " ".join(str(shape).split())
    if not texture or not shape:
        raise ValueError(f"cannot describe an object with texture {texture!r} and shape {shape!r}")
    return f"the {texture} {shape}"


def describe_asset(obj_info: Mapping) -> str:
    """Description of an object placeholder from its obj_info ({obj_name, obj_color} in VIMA; texture_name is
    accepted too, since the simulator's meta info uses that name)."""
    texture = obj_info.get("obj_color", obj_info.get("texture_name"))
    shape = obj_info.get("obj_name")
    if texture is None or shape is None:
        raise ValueError(f"obj_info lacks a texture or shape name: {dict(obj_info)!r}")
    return describe_object(str(texture), str(shape))
