"""The leader's rear ArUco marker: its image and where it sits on the robot.

The marker is a textured quad drawn in the 3D scene in the leader's own
frame, so perspective, lighting-free shading, blur and occlusion come from the
renderer, exactly as a printed tag on a real robot would look. ``size_m`` is
the black square's side (OpenCV's marker length); a white quiet zone of
``border_cells`` marker cells surrounds it, because a detector needs contrast
at the black edge.

Leader frame (the duckiebot mesh's): +x forward, +y up, +z to the robot's right.
"""

from __future__ import annotations

import ctypes
import math
from functools import cached_property

import msgspec
import numpy as np

from shared.contract import LEADER_BODY, LEADER_MARKER

CELLS = 6  # 4x4 data cells plus the one-cell black frame on each side


class MarkerSpec(msgspec.Struct, frozen=True, forbid_unknown_fields=True, dict=True):
    """The marker as the sim draws it. Its id and size are the contract's (the tracker looks for the same),
    overridable for experiments; the sim's ``marker`` parameters convert into it (an unknown key is an error).
    ``dict=True`` gives the struct the instance dict that the cached ``image`` needs."""

    marker_id: int = LEADER_MARKER.id
    size_m: float = LEADER_MARKER.size_m
    centre_height_m: float = LEADER_BODY.marker_height_m  # above the floor
    rear_x_m: float = -LEADER_BODY.centre_to_rear_m  # just behind the mesh's rear face (-0.1005)
    border_cells: float = 1.0
    px_per_cell: int = 24

    def __post_init__(self):
        if not 0 <= self.marker_id < 50:
            raise ValueError(f"marker id {self.marker_id} is not in {LEADER_MARKER.dictionary} (0..49)")
        if not 0.01 <= self.size_m <= 0.12:
            raise ValueError(f"marker size {self.size_m} m does not fit on a duckiebot's rear (0.01..0.12 m)")

    @property
    def quad_half_m(self) -> float:
        """Half the side of the white backing, quiet zone included."""
        return self.size_m / 2 * (CELLS + 2 * self.border_cells) / CELLS

    def corners_local(self, with_border: bool = False) -> np.ndarray:
        """(4, 3) corners in the leader frame, OpenCV's order as seen from behind:
        top-left, top-right, bottom-right, bottom-left."""
        h = self.quad_half_m if with_border else self.size_m / 2
        y0, x = self.centre_height_m, self.rear_x_m
        # Seen from behind the robot, its right (+z) is the viewer's right.
        return np.array([[x, y0 + h, -h], [x, y0 + h, h], [x, y0 - h, h], [x, y0 - h, -h]])

    def corners_world(self, pos: np.ndarray, angle: float) -> np.ndarray:
        """The black square's corners in simulator coordinates for a leader at (pos, angle)."""
        c, s = math.cos(angle), math.sin(angle)
        local = self.corners_local()
        # glRotatef(angle deg about +y): local +x -> (cos, 0, -sin), +z -> (sin, 0, cos).
        world = np.empty_like(local)
        world[:, 0] = pos[0] + c * local[:, 0] + s * local[:, 2]
        world[:, 1] = local[:, 1]
        world[:, 2] = pos[2] - s * local[:, 0] + c * local[:, 2]
        return world

    @cached_property
    def image(self) -> np.ndarray:
        """Grey uint8 texture: the marker with its white quiet zone."""
        import cv2

        aruco = cv2.aruco
        dictionary = aruco.getPredefinedDictionary(getattr(aruco, LEADER_MARKER.dictionary))
        side = CELLS * self.px_per_cell
        marker = aruco.generateImageMarker(dictionary, self.marker_id, side)
        pad = int(round(self.border_cells * self.px_per_cell))
        return cv2.copyMakeBorder(marker, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=255)


class MarkerQuad:
    """Draws a MarkerSpec's texture with OpenGL in the current (leader) frame."""

    def __init__(self, spec: MarkerSpec, brightness: float = 0.92):
        self.spec = spec
        self.brightness = brightness
        self._texture = None

    def _upload(self):
        from pyglet import gl

        img = np.ascontiguousarray(np.repeat(self.spec.image[:, :, None], 3, axis=2))
        tex = gl.GLuint()
        gl.glGenTextures(1, tex)
        gl.glBindTexture(gl.GL_TEXTURE_2D, tex)
        gl.glPixelStorei(gl.GL_UNPACK_ALIGNMENT, 1)
        gl.glTexParameteri(gl.GL_TEXTURE_2D, gl.GL_TEXTURE_MIN_FILTER, gl.GL_LINEAR)
        gl.glTexParameteri(gl.GL_TEXTURE_2D, gl.GL_TEXTURE_MAG_FILTER, gl.GL_LINEAR)
        gl.glTexParameteri(gl.GL_TEXTURE_2D, gl.GL_TEXTURE_WRAP_S, gl.GL_CLAMP_TO_EDGE)
        gl.glTexParameteri(gl.GL_TEXTURE_2D, gl.GL_TEXTURE_WRAP_T, gl.GL_CLAMP_TO_EDGE)
        h, w = img.shape[:2]
        gl.glTexImage2D(gl.GL_TEXTURE_2D, 0, gl.GL_RGB, w, h, 0, gl.GL_RGB, gl.GL_UNSIGNED_BYTE,
                        img.ctypes.data_as(ctypes.POINTER(gl.GLubyte)))
        self._texture = tex

    def draw(self, unit_scale: float = 1.0) -> None:
        """Draw in the leader frame; ``unit_scale`` undoes the mesh scale
        applied to the current matrix, so the marker keeps its true size."""
        from pyglet import gl

        if self._texture is None:
            self._upload()
        corners = self.spec.corners_local(with_border=True) / unit_scale
        gl.glPushAttrib(gl.GL_ENABLE_BIT | gl.GL_CURRENT_BIT | gl.GL_TEXTURE_BIT)
        # A printed tag under room light: unlit, so its contrast does not depend on the sun's angle.
        gl.glDisable(gl.GL_LIGHTING)
        gl.glEnable(gl.GL_TEXTURE_2D)
        gl.glBindTexture(gl.GL_TEXTURE_2D, self._texture)
        gl.glColor4f(self.brightness, self.brightness, self.brightness, 1.0)
        gl.glBegin(gl.GL_QUADS)
        # Texture rows run top-down; GL's t runs bottom-up.
        for (u, v), corner in zip(((0, 0), (1, 0), (1, 1), (0, 1)), corners):
            gl.glTexCoord2f(u, v)
            gl.glVertex3f(*corner)
        gl.glEnd()
        gl.glPopAttrib()
