"""Rasteriser vs moderngl on an EGL headless context (Mesa llvmpipe): same mesh, same camera, same size.

Ours: :func:`drawover.view.raster.rasterize` (depth + face id, and in the second row perspective-correct
barycentrics, numba; the first row uses ``barycentrics=False``, as the peer draws no barycentrics there).
Peer: a moderngl framebuffer with a 32-bit depth texture and an ``R32I`` attachment written with
``gl_PrimitiveID``; each repeat uploads the world vertices, clears, draws and reads back the depth and the
face ids (``glFinish`` implied by the read). A second peer row adds an ``RGB32F`` barycentric attachment
(unindexed vertices, one corner weight each), the work our rasteriser always does.

The face ids of the two are compared pixel by pixel as a check that both drew the same picture.
"""

from __future__ import annotations

import numpy as np

from benchmarks._util import Row, failure, have, side_by_side, timed_row
from benchmarks.bench_raster import icosphere
from drawover.view.camera import look_at_camera
from drawover.view.raster import rasterize

SECTION = "1. rasteriser"
TARGET = "ours <= 0.5x llvmpipe's time"

_VS = """
#version 330
uniform mat4 mvp;
in vec3 in_pos;
{bary_in}
void main() {{ gl_Position = mvp * vec4(in_pos, 1.0); {bary_set} }}
"""
_FS = """
#version 330
{bary_in}
layout(location = 0) out int face;
{bary_out}
void main() {{ face = gl_PrimitiveID + 1; {bary_write} }}
"""


def gl_projection(cam) -> np.ndarray:
    """Clip-space matrix reproducing drawover's pinhole: pixel row 0 at the top (so no flip on read-back)."""
    W, H = cam.width, cam.height
    n, f = cam.znear, cam.zfar
    P = np.zeros((4, 4))
    P[0, 0] = 2 * cam.fx / W
    P[0, 2] = 1 - 2 * cam.cx / W
    P[1, 1] = -2 * cam.fy / H  # ndc_y = 2 y_pixel / H - 1, y down
    P[1, 2] = 1 - 2 * cam.cy / H
    P[2, 2] = -(f + n) / (f - n)
    P[2, 3] = -2 * f * n / (f - n)
    P[3, 2] = -1.0
    return P @ np.linalg.inv(cam.T_world_camera)


class GLRaster:
    def __init__(self, cam, faces: np.ndarray, bary: bool):
        import moderngl

        self.ctx = moderngl.create_standalone_context(backend="egl")
        self.info = f"{self.ctx.info['GL_RENDERER']}; {self.ctx.info['GL_VERSION']}"
        W, H = cam.width, cam.height
        self.bary, self.faces, self.size = bary, np.asarray(faces, np.int64), (W, H)
        subs = dict(bary_in="", bary_set="", bary_out="", bary_write="")
        if bary:
            subs = dict(bary_in="in vec3 in_b;\nout vec3 v_b;", bary_set="v_b = in_b;", bary_out="", bary_write="")
            fs_in = "in vec3 v_b;"
            fs_out = "layout(location = 1) out vec3 bary;"
            fs_write = "bary = v_b;"
        vs = _VS.format(**subs)
        fs = _FS.format(
            bary_in=fs_in if bary else "", bary_out=fs_out if bary else "", bary_write=fs_write if bary else ""
        )
        self.prog = self.ctx.program(vertex_shader=vs, fragment_shader=fs)
        self.prog["mvp"].write(gl_projection(cam).T.astype("f4").tobytes())  # column-major
        self.id_tex = self.ctx.texture((W, H), 1, dtype="i4")
        self.depth = self.ctx.depth_texture((W, H))
        att = [self.id_tex]
        if bary:
            self.b_tex = self.ctx.texture((W, H), 3, dtype="f4")
            att.append(self.b_tex)
        self.fbo = self.ctx.framebuffer(color_attachments=att, depth_attachment=self.depth)
        n = len(self.faces)
        if bary:
            self.vbo = self.ctx.buffer(reserve=n * 3 * 3 * 4)
            corners = np.tile(np.eye(3, dtype="f4"), (n, 1))
            self.bbo = self.ctx.buffer(corners.tobytes())
            self.vao = self.ctx.vertex_array(self.prog, [(self.vbo, "3f", "in_pos"), (self.bbo, "3f", "in_b")])
        else:
            self.ibo = self.ctx.buffer(self.faces.astype("i4").tobytes())
            self.vbo = None
            self.vao = None
        self.ctx.enable(self.ctx.DEPTH_TEST)

    def __call__(self, vertices: np.ndarray):
        v = np.asarray(vertices, "f4")
        if self.bary:
            self.vbo.write(v[self.faces.reshape(-1)].tobytes())
        else:
            if self.vbo is None:
                self.vbo = self.ctx.buffer(reserve=v.nbytes)
                self.vao = self.ctx.vertex_array(self.prog, [(self.vbo, "3f", "in_pos")], index_buffer=self.ibo)
            self.vbo.write(v.tobytes())
        self.fbo.use()
        self.fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)  # face id + 1, so background reads 0 -> -1
        self.vao.render()
        W, H = self.size
        ids = np.frombuffer(self.fbo.read(attachment=0, components=1, dtype="i4"), "i4").reshape(H, W) - 1
        depth = np.frombuffer(self.depth.read(), "f4").reshape(H, W)
        out = {"face_id": ids, "depth": depth}
        if self.bary:
            out["bary"] = np.frombuffer(self.b_tex.read(), "f4").reshape(H, W, 3)
        return out

    def release(self):
        self.ctx.release()


def run(quick: bool) -> list[Row]:
    sub, size, repeats = (3, 256, 5) if quick else (5, 1024, 30)
    v, f = icosphere(sub)
    cam = look_at_camera([0.3, 0.4, 3.0], [0.0, 0.0, 0.0], yfov_deg=42.0, width=size, height=size)
    label = f"{len(f):,} triangles, {size}x{size}"
    rows: list[Row] = []
    rb = rasterize(cam, v, f)
    for bary in (False, True):
        ours = lambda bary=bary: rasterize(cam, v, f, barycentrics=bary)  # noqa: E731 - like for like with GL
        name = f"fill+depth+face id, read-back ({label})" + (" + barycentrics" if bary else "")
        try:
            gl = GLRaster(cam, f, bary)
            out = gl(v)
        except Exception as exc:  # noqa: BLE001 - any failure to start EGL is reported, not raised
            why = "not installed: moderngl" if not have("moderngl") else f"failed: {failure(exc)}"
            a, _, _ = side_by_side(ours, None, repeats)
            rows.append(timed_row(SECTION, name, a, peer_name="moderngl (EGL, llvmpipe)", target=TARGET, status=why))
            continue
        cov_gl, cov = out["face_id"] >= 0, rb.face_id >= 0
        either = cov_gl | cov
        agree = float(np.mean(out["face_id"][either] == rb.face_id[either])) if either.any() else 1.0
        a, b, r = side_by_side(ours, lambda gl=gl: gl(v), repeats)
        import moderngl

        row = timed_row(SECTION, name, a, b, r, peer_name=f"moderngl {moderngl.__version__}, EGL", target=TARGET)
        row.met = row.ratio <= 0.5
        row.notes = f"GL: {gl.info}; same face id on {100 * agree:.2f}% of covered pixels"
        row.extra = {"face_id_agreement": agree, "coverage": float(cov.mean())}
        gl.release()
        rows.append(row)
    return rows
