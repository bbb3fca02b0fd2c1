"""Sample a glTF animation at given times and pose the node tree: world matrices and morph weights.

The glTF rules (LINEAR, STEP, CUBICSPLINE; rotations slerped, times clamped at both ends), written with numpy
over all sample times at once.
"""

from __future__ import annotations

import numpy as np

from .glb import Glb


def quat_xyzw_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices of unit quaternions. ``(..., 4) quat_xyzw -> (..., 3, 3)``."""
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def trs_matrix(t: np.ndarray, q_xyzw: np.ndarray, s: np.ndarray) -> np.ndarray:
    """``T @ R @ S`` as 4×4 matrices. ``(..., 3), (..., 4), (..., 3) -> (..., 4, 4)``."""
    out = np.zeros(t.shape[:-1] + (4, 4))
    out[..., :3, :3] = quat_xyzw_to_matrix(q_xyzw) * s[..., None, :]
    out[..., :3, 3] = t
    out[..., 3, 3] = 1.0
    return out


def sample(times: np.ndarray, values: np.ndarray, interpolation: str, t: np.ndarray, rotation: bool) -> np.ndarray:
    """One sampler's value at times ``t``.

    Parameters
    ----------
    times : (K,) float64, seconds, increasing
    values : (K, W) float64, or (3K, W) for CUBICSPLINE (in-tangent, value, out-tangent per key)
    interpolation : {"LINEAR", "STEP", "CUBICSPLINE"}
    t : (T,) float64, seconds
    rotation : bool
        Quaternions: LINEAR slerps, and every result is normalized.

    Returns
    -------
    (T, W) float64
    """
    cubic = interpolation == "CUBICSPLINE"
    v = values.reshape(len(times), 3, -1) if cubic else values
    key_v = v[:, 1] if cubic else v
    if len(times) == 1:
        return np.repeat(key_v[:1], len(t), axis=0)
    tc = np.clip(t, times[0], times[-1])
    i = np.clip(np.searchsorted(times, tc, side="right") - 1, 0, len(times) - 2)
    dt = times[i + 1] - times[i]
    u = ((tc - times[i]) / dt)[:, None]
    a, b = key_v[i], key_v[i + 1]
    if interpolation == "STEP":
        out = np.where(u >= 1.0, b, a)
    elif cubic:
        m0, m1 = v[i, 2] * dt[:, None], v[i + 1, 0] * dt[:, None]
        u2, u3 = u * u, u * u * u
        out = (2 * u3 - 3 * u2 + 1) * a + (u3 - 2 * u2 + u) * m0 + (-2 * u3 + 3 * u2) * b + (u3 - u2) * m1
    elif rotation:
        dot = np.sum(a * b, axis=1, keepdims=True)
        b = np.where(dot < 0, -b, b)  # the short way round
        dot = np.abs(dot)
        theta = np.arccos(np.clip(dot, -1.0, 1.0))
        sin = np.sin(theta)
        near = sin < 1e-8
        wa = np.where(near, 1 - u, np.sin((1 - u) * theta) / np.where(near, 1, sin))
        wb = np.where(near, u, np.sin(u * theta) / np.where(near, 1, sin))
        out = wa * a + wb * b
    else:
        out = a + u * (b - a)
    if rotation:
        out = out / np.linalg.norm(out, axis=1, keepdims=True)
    return out


def _rest_trs(node: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if "matrix" in node:  # column-major; decomposed once (a node the clip animates has none, by the spec)
        m = np.array(node["matrix"], dtype=np.float64).reshape(4, 4).T
        s = np.linalg.norm(m[:3, :3], axis=0)
        r = m[:3, :3] / s
        if np.linalg.det(r) < 0:
            s[0], r[:, 0] = -s[0], -r[:, 0]
        return m[:3, 3].copy(), _matrix_to_quat_xyzw(r), s
    t = np.array(node.get("translation", [0, 0, 0]), dtype=np.float64)
    q = np.array(node.get("rotation", [0, 0, 0, 1]), dtype=np.float64)
    s = np.array(node.get("scale", [1, 1, 1]), dtype=np.float64)
    return t, q, s


def _matrix_to_quat_xyzw(r: np.ndarray) -> np.ndarray:
    w = np.sqrt(max(0.0, 1 + r[0, 0] + r[1, 1] + r[2, 2])) / 2
    x = np.copysign(np.sqrt(max(0.0, 1 + r[0, 0] - r[1, 1] - r[2, 2])) / 2, r[2, 1] - r[1, 2])
    y = np.copysign(np.sqrt(max(0.0, 1 - r[0, 0] + r[1, 1] - r[2, 2])) / 2, r[0, 2] - r[2, 0])
    z = np.copysign(np.sqrt(max(0.0, 1 - r[0, 0] - r[1, 1] + r[2, 2])) / 2, r[1, 0] - r[0, 1])
    return np.array([x, y, z, w])


def pose_nodes(glb: Glb, animation: int | None, t: np.ndarray) -> tuple[np.ndarray, dict[int, np.ndarray]]:
    """World matrices of every node, and the morph weights the clip animates, at times ``t``.

    Parameters
    ----------
    glb : Glb
    animation : int or None
        The animation to play; None for the nodes' rest transforms.
    t : (T,) float64, seconds

    Returns
    -------
    T_world_node : (T, N, 4, 4) float64
        In the file's world space (+Y up).
    weights : dict of node index -> (T, M) float64
        Morph weights of the nodes whose ``weights`` the clip animates.
    """
    nodes = glb.doc.get("nodes", [])
    T = len(t)
    trs = [list(_rest_trs(n)) for n in nodes]
    local = [[np.repeat(c[None], T, axis=0) for c in node_trs] for node_trs in trs]
    weights: dict[int, np.ndarray] = {}
    if animation is not None:
        anim = glb.doc["animations"][animation]
        for ch in anim["channels"]:
            target = ch["target"]
            if "node" not in target:
                continue
            smp = anim["samplers"][ch["sampler"]]
            times = glb.accessor(smp["input"])[:, 0]
            values = glb.accessor(smp["output"])
            path = target["path"]
            interp = smp.get("interpolation", "LINEAR")
            if path == "weights":
                width = values.size // (len(times) * (3 if interp == "CUBICSPLINE" else 1))
                weights[target["node"]] = sample(times, values.reshape(-1, width), interp, t, rotation=False)
                continue
            slot = {"translation": 0, "rotation": 1, "scale": 2}.get(path)
            if slot is not None:
                local[target["node"]][slot] = sample(times, values, interp, t, rotation=path == "rotation")
    M_local = np.stack([trs_matrix(*c) for c in local], axis=1) if nodes else np.zeros((T, 0, 4, 4))
    parent = np.full(len(nodes), -1)
    for i, n in enumerate(nodes):
        for c in n.get("children", []):
            parent[c] = i
    T_world = np.empty_like(M_local)
    done = np.zeros(len(nodes), dtype=bool)

    def visit(i: int) -> None:  # parents first; a loop over nodes (tens), never over vertices
        if done[i]:
            return
        if parent[i] >= 0:
            visit(parent[i])
            T_world[:, i] = T_world[:, parent[i]] @ M_local[:, i]
        else:
            T_world[:, i] = M_local[:, i]
        done[i] = True

    for i in range(len(nodes)):
        visit(i)
    return T_world, weights
