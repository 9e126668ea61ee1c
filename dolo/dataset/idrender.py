"""Per-object ID renders of the sim's camera: which object owns each pixel.

gym-duckietown's own segmentation mode (``render_obs(segment=True)``) fails on
6.1.34 (its segmented mesh loader raises on a list) and colours by mesh name, so
two duckiebots would share a colour anyway. Here we draw the objects ourselves,
flat (no light, no texture, no per-vertex colour), with exactly the camera the sim
renders with, into our own single-sample framebuffer, so a pixel's colour is an
exact object id with no blended edges.

Two passes:
- ``ids``: depth-tested, ground included (as id 0), so each pixel holds the nearest
  object: the visible pixels of every object, occlusion by other objects included.
- ``coverage``: no depth test, each object ORs its own bit into the pixels it covers,
  so one pass gives every object's unoccluded silhouette area at once; with a
  widened field of view (``zoom``) the silhouette beyond the image border counts too.
"""

from __future__ import annotations

import ctypes
import math

import numpy as np
import pyglet
from pyglet import gl

from services.sim import simulator as simmod

BITS = 24  # objects per coverage pass: one bit each over R, G, B
NEAR, FAR = 0.04, 100.0  # the sim's gluPerspective clip planes


class IdRenderer:
    def __init__(self, sim):
        self.sim = sim
        self.width, self.height = int(sim.camera_width), int(sim.camera_height)
        self._flat: dict[int, list] = {}
        self._pixels = np.zeros((self.height, self.width, 3), np.uint8)
        sim.shadow_window.switch_to()
        self.fbo = gl.GLuint(0)
        gl.glGenFramebuffers(1, ctypes.byref(self.fbo))
        gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, self.fbo)
        colour, depth = gl.GLuint(0), gl.GLuint(0)
        gl.glGenRenderbuffers(1, ctypes.byref(colour))
        gl.glBindRenderbuffer(gl.GL_RENDERBUFFER, colour)
        gl.glRenderbufferStorage(gl.GL_RENDERBUFFER, gl.GL_RGBA8, self.width, self.height)
        gl.glFramebufferRenderbuffer(gl.GL_FRAMEBUFFER, gl.GL_COLOR_ATTACHMENT0, gl.GL_RENDERBUFFER, colour)
        gl.glGenRenderbuffers(1, ctypes.byref(depth))
        gl.glBindRenderbuffer(gl.GL_RENDERBUFFER, depth)
        gl.glRenderbufferStorage(gl.GL_RENDERBUFFER, gl.GL_DEPTH_COMPONENT24, self.width, self.height)
        gl.glFramebufferRenderbuffer(gl.GL_FRAMEBUFFER, gl.GL_DEPTH_ATTACHMENT, gl.GL_RENDERBUFFER, depth)
        status = gl.glCheckFramebufferStatus(gl.GL_FRAMEBUFFER)
        gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, 0)
        if status != gl.GL_FRAMEBUFFER_COMPLETE:
            raise RuntimeError(f"ID framebuffer incomplete (status {status:#x})")

    # --- passes ---------------------------------------------------------------------

    def ids(self, objects: list) -> np.ndarray:
        """(H, W) int32: k + 1 where objects[k] is the nearest surface, 0 elsewhere
        (ground, tiles, sky). Other sim objects not in the list still occlude (as 0)."""
        if len(objects) > 255:
            raise ValueError("at most 255 objects per ID pass")
        index = {id(o): k + 1 for k, o in enumerate(objects)}
        self._begin(zoom=1.0, depth=True)
        # The ground plane occludes anything below it, as in the sim's render.
        gl.glColor3ub(0, 0, 0)
        gl.glPushMatrix()
        gl.glScalef(50, 0.01, 50)
        self.sim.ground_vlist.draw(gl.GL_QUADS)
        gl.glPopMatrix()
        for obj in self.sim.objects:
            if not obj.visible:
                continue
            k = index.get(id(obj), 0)
            gl.glColor3ub(k, 0, 0)
            self._draw(obj)
        img = self._end()
        return img[:, :, 0].astype(np.int32)

    def coverage(self, objects: list, zoom: float = 1.0) -> np.ndarray:
        """(len(objects),) pixel counts of each object's silhouette drawn alone, at a
        field of view widened so that tan(fov/2) grows by ``zoom`` (one pixel then
        stands for zoom**2 pixels of the real image; the caller scales)."""
        counts = np.zeros(len(objects), np.int64)
        for start in range(0, len(objects), BITS):
            chunk = objects[start:start + BITS]
            self._begin(zoom=zoom, depth=False)
            gl.glEnable(gl.GL_COLOR_LOGIC_OP)
            gl.glLogicOp(gl.GL_OR)
            for bit, obj in enumerate(chunk):
                value = [0, 0, 0]
                value[bit // 8] = 1 << (bit % 8)
                gl.glColor3ub(*value)
                self._draw(obj)
            img = self._end()
            packed = img[:, :, 0].astype(np.uint32) | (img[:, :, 1].astype(np.uint32) << 8) \
                | (img[:, :, 2].astype(np.uint32) << 16)
            for bit in range(len(chunk)):
                counts[start + bit] = int(np.count_nonzero(packed & np.uint32(1 << bit)))
        return counts

    # --- GL -------------------------------------------------------------------------

    def _begin(self, zoom: float, depth: bool) -> None:
        sim = self.sim
        sim.shadow_window.switch_to()
        gl.glPushAttrib(gl.GL_ALL_ATTRIB_BITS)
        gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, self.fbo)
        gl.glViewport(0, 0, self.width, self.height)
        for cap in (gl.GL_LIGHTING, gl.GL_TEXTURE_2D, gl.GL_BLEND, gl.GL_DITHER, gl.GL_MULTISAMPLE,
                    gl.GL_POLYGON_SMOOTH, gl.GL_COLOR_MATERIAL, gl.GL_CULL_FACE):
            gl.glDisable(cap)
        if depth:
            gl.glEnable(gl.GL_DEPTH_TEST)
        else:
            gl.glDisable(gl.GL_DEPTH_TEST)
        gl.glClearColor(0, 0, 0, 1)
        gl.glClearDepth(1.0)
        gl.glClear(gl.GL_COLOR_BUFFER_BIT | gl.GL_DEPTH_BUFFER_BIT)
        fov = sim.cam_fov_y
        if zoom != 1.0:
            fov = math.degrees(2 * math.atan(zoom * math.tan(math.radians(fov) / 2)))
        gl.glMatrixMode(gl.GL_PROJECTION)
        gl.glLoadIdentity()
        gl.gluPerspective(fov, self.width / float(self.height), NEAR, FAR)
        # The sim's follower camera (Simulator._render_img, top_down False), noise included.
        pos = sim.cur_pos
        if sim.domain_rand:
            pos = pos + sim.randomization_settings["camera_noise"]
        x, y, z = pos + sim.cam_offset
        dx, dy, dz = simmod.gd.get_dir_vec(sim.cur_angle)
        gl.glMatrixMode(gl.GL_MODELVIEW)
        gl.glLoadIdentity()
        y += sim.cam_height
        gl.glRotatef(sim.cam_angle[0], 1, 0, 0)
        gl.glRotatef(sim.cam_angle[1], 0, 1, 0)
        gl.glRotatef(sim.cam_angle[2], 0, 0, 1)
        gl.glTranslatef(0, 0, simmod.CAMERA_FORWARD_M)
        gl.gluLookAt(x, y, z, x + dx, y + dy, z + dz, 0.0, 1.0, 0.0)

    def _end(self) -> np.ndarray:
        gl.glFinish()
        gl.glReadPixels(0, 0, self.width, self.height, gl.GL_RGB, gl.GL_UNSIGNED_BYTE,
                        self._pixels.ctypes.data_as(ctypes.POINTER(gl.GLubyte)))
        gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, 0)
        gl.glPopAttrib()
        return np.flip(self._pixels, axis=0).copy()  # GL rows run bottom-up

    def _draw(self, obj) -> None:
        """The object's mesh in the transform WorldObj.render uses, positions only."""
        gl.glPushMatrix()
        gl.glTranslatef(*obj.pos)
        gl.glScalef(obj.scale, obj.scale, obj.scale)
        gl.glRotatef(getattr(obj, "x_rot", 0.0), 1, 0, 0)
        gl.glRotatef(obj.y_rot, 0, 1, 0)
        gl.glRotatef(getattr(obj, "z_rot", 0.0), 0, 0, 1)
        for vlist in self._flat_lists(obj.mesh):
            vlist.draw(gl.GL_TRIANGLES)
        quad = getattr(obj, "_quad", None)
        if quad is not None and getattr(obj, "draw_marker", True):
            # The leader's marker is part of what a detector sees of it.
            gl.glBegin(gl.GL_QUADS)
            for corner in quad.spec.corners_local(with_border=True) / obj.scale:
                gl.glVertex3f(*corner)
            gl.glEnd()
        gl.glPopMatrix()

    def _flat_lists(self, mesh) -> list:
        key = id(mesh)
        if key not in self._flat:
            # Vertex positions alone: without the mesh's colour array glColor sets the pixel.
            self._flat[key] = [pyglet.graphics.vertex_list(len(v.vertices) // 3, ("v3f", list(v.vertices)))
                               for v in mesh.vlists]
        return self._flat[key]
