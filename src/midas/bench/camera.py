"""The two observation cameras: near-orthographic, as in VIMA-Bench.

VIMA-Bench places its cameras ~1 km away with a ~0.03° field of view to get an almost orthographic image
(spec/vima-bench.md §5). We do the same (a true orthographic matrix renders nothing in pybullet's TinyRenderer,
measured on 3.2.7), with a tight near/far range around the scene for depth precision, and the original's pixel
<-> world mapping, measured on VIMABench 97e0af1 from where its 0.5 x 1 m workspace plate lands (issue 21):
251 px per metre, so a view covers 0.51 x 1.02 m as §5 says and a thin band of the ground (id 0) shows around the
plate (1393 ground pixels in the top view, 10429 in the front view, both exactly the original's) — top: plate rows
1-125 and columns 3-253 of 128 x 256, row = 64 + 251 (x - 0.5), col = 128 + 251 y; front: looking down at 45°,
plate rows 35-123.

Lighting is the original's too: a horizontal surface renders at 0.94 of its colour (a flat red block's top is
RGB 239/81/83 there), the plate at 47 and the ground at 239."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pybullet as p

from midas.bench.constants import IMAGE_HEIGHT, IMAGE_WIDTH

PIXELS_PER_METRE = 251.0
_HALF_W = IMAGE_WIDTH / PIXELS_PER_METRE / 2  # 0.51 m
_HALF_H = IMAGE_HEIGHT / PIXELS_PER_METRE / 2  # 0.255 m
_S = np.sqrt(0.5)


DISTANCE = 1000.0  # metres from the camera to its target
_FOV_DEG = float(np.degrees(2 * np.arctan(_HALF_H / DISTANCE)))


@dataclass(frozen=True)
class Camera:
    name: str
    eye: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float]

    @property
    def view_matrix(self) -> list[float]:
        return list(p.computeViewMatrix(self.eye, self.target, self.up))

    @property
    def projection_matrix(self) -> list[float]:
        return list(p.computeProjectionMatrixFOV(_FOV_DEG, _HALF_W / _HALF_H, DISTANCE - 2.0, DISTANCE + 2.0))


# Top: straight down over the workspace centre; image "up" is -x so rows grow with x, columns with y.
_TOP_TARGET = (0.5, 0.0, 0.0)
TOP = Camera("top", eye=(_TOP_TARGET[0], _TOP_TARGET[1], DISTANCE), target=_TOP_TARGET, up=(-1.0, 0.0, 0.0))
# Front: from +x, 45° down, aimed so that the plate covers rows 35-123 as in the original.
_FRONT_TARGET = (0.4110, 0.0, 0.0)
FRONT = Camera(
    "front",
    eye=(_FRONT_TARGET[0] + DISTANCE * _S, 0.0, DISTANCE * _S),
    target=_FRONT_TARGET,
    up=(-_S, 0.0, _S),
)
CAMERAS = {"front": FRONT, "top": TOP}

# TinyRenderer lighting: a top face renders at ambient + diffuse * 0.91 of its colour. These give the original's
# 0.94 (plate 47, ground 239, flat red 239/81/83 on top); the former (0.45, 0.7, 0.05) gave 1.12, 5-9 levels
# brighter on the dark plate.
LIGHT_AMBIENT, LIGHT_DIFFUSE, LIGHT_SPECULAR = 0.39, 0.6, 0.0


def render(client: int, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Render one view with the CPU TinyRenderer: RGB (3, H, W) uint8 and raw body ids (H, W) int32 (-1 = none)."""
    _, _, rgba, _, seg = p.getCameraImage(
        IMAGE_WIDTH,
        IMAGE_HEIGHT,
        camera.view_matrix,
        camera.projection_matrix,
        renderer=p.ER_TINY_RENDERER,
        shadow=0,
        lightDirection=[0.4, 0.2, 1.0],
        lightDiffuseCoeff=LIGHT_DIFFUSE,
        lightAmbientCoeff=LIGHT_AMBIENT,
        lightSpecularCoeff=LIGHT_SPECULAR,
        physicsClientId=client,
    )
    rgb = np.asarray(rgba, dtype=np.uint8).reshape(IMAGE_HEIGHT, IMAGE_WIDTH, 4)[..., :3].transpose(2, 0, 1)
    return np.ascontiguousarray(rgb), np.asarray(seg, dtype=np.int32).reshape(IMAGE_HEIGHT, IMAGE_WIDTH)


def world_to_top_pixel(x: float, y: float) -> tuple[float, float]:
    """(row, col) of a table point in the top view."""
    return (
        IMAGE_HEIGHT / 2 + (x - _TOP_TARGET[0]) * PIXELS_PER_METRE,
        IMAGE_WIDTH / 2 + (y - _TOP_TARGET[1]) * PIXELS_PER_METRE,
    )


def project(camera: Camera, xyz: tuple[float, float, float]) -> tuple[float, float]:
    """(row, col) of a world point in `camera`'s image, through the same matrices the renderer uses, so a mark
    drawn there lands on the rendered point in either view (the front view has no closed form like the top's)."""
    view = np.asarray(camera.view_matrix, np.float64).reshape(4, 4).T  # pybullet matrices are column-major
    proj = np.asarray(camera.projection_matrix, np.float64).reshape(4, 4).T
    clip = proj @ view @ np.array([*xyz, 1.0])
    ndc_x, ndc_y = clip[0] / clip[3], clip[1] / clip[3]
    return float((1.0 - ndc_y) / 2 * IMAGE_HEIGHT), float((ndc_x + 1.0) / 2 * IMAGE_WIDTH)
