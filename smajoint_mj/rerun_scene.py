"""The MJCF model as rerun primitives: static geoms per body, body poses and tendon paths per frame.

Nothing here is hand-placed: every geom of the compiled model becomes a rerun primitive
(box, cylinder, capsule, ellipsoid/sphere, plane, mesh) logged once, static, under its
body's entity in the body's own frame; each logged frame then carries one
``Transform3D`` per body (its world pose, ``xpos``/``xquat``) and one line strip per
spatial tendon following MuJoCo's wrap path, with the arcs over wrapped cylinders and
spheres resampled so the wire visibly runs around the grooves and bearings.

Entity layout::

    world/bodies/<body>             Transform3D (world pose) per frame
    world/bodies/<body>/<geom>      static primitive, in the body frame
    world/tendons/<tendon>          LineStrips3D per frame

Only :mod:`smajoint_mj.rerun_log` imports this module (rerun is loaded on demand).
"""
from __future__ import annotations

import math
import re

import mujoco
import numpy as np
import rerun as rr

BODIES = "world/bodies"
TENDONS = "world/tendons"
ARC_STEP_RAD = math.radians(6.0)  # resampling step on wrapped arcs
PLANE_THICKNESS = 5e-4  # a plane is drawn as a thin slab, m
PLANE_COLOUR = (0.18, 0.25, 0.33, 1.0)  # textured planes (the checker floor) get a flat slate colour
# Wires are drawn thicker than the model's tendon width so they can be seen (a visual choice only).
WIRE_RADIUS_SCALE = {"sma_": 2.5, "": 1.5}
_G = mujoco.mjtGeom
_WRAP_CYLINDER = int(mujoco.mjtWrap.mjWRAP_CYLINDER)
_WRAP_SPHERE = int(mujoco.mjtWrap.mjWRAP_SPHERE)


def entity_name(name: str, fallback: str) -> str:
    """A MuJoCo name as one entity-path part (rerun allows letters, digits, '_', '-', '.')."""
    return re.sub(r"[^A-Za-z0-9_.\-]", "_", name) if name else fallback


def xyzw(wxyz: np.ndarray) -> np.ndarray:
    """MuJoCo quaternions are (w, x, y, z); rerun wants (x, y, z, w). Works on (..., 4)."""
    wxyz = np.asarray(wxyz, dtype=float)
    return np.concatenate([wxyz[..., 1:], wxyz[..., :1]], axis=-1)


def _rgba_u8(rgba) -> np.ndarray:
    return np.clip(np.round(np.asarray(rgba, dtype=float) * 255), 0, 255).astype(np.uint8)


class MjcfScene:
    """A compiled model drawn in rerun. ``frames(qpos)`` gives the per-frame columns."""

    def __init__(self, model: mujoco.MjModel) -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        m = model
        names = [entity_name(m.body(i).name, f"body_{i}") for i in range(m.nbody)]
        self.body_paths = [f"{BODIES}/{n}" for n in names]
        self.body_names = names
        # Bodies that can move get a transform per frame; the world body is the root frame itself.
        self.moving_bodies = list(range(1, m.nbody))
        self.tendon_names = [entity_name(m.tendon(i).name, f"tendon_{i}") for i in range(m.ntendon)]
        # Only spatial tendons (with a path) are drawn.
        self.spatial_tendons = [
            i for i in range(m.ntendon)
            if m.tendon_num[i] > 0 and m.wrap_type[m.tendon_adr[i]] != int(mujoco.mjtWrap.mjWRAP_JOINT)
        ]
        self.tendon_paths = {i: f"{TENDONS}/{self.tendon_names[i]}" for i in self.spatial_tendons}
        # Sidesite of every geom wrap of a tendon, keyed by (tendon, geom).
        self._sidesite: dict[tuple[int, int], int] = {}
        for t in self.spatial_tendons:
            for w in range(m.tendon_adr[t], m.tendon_adr[t] + m.tendon_num[t]):
                if m.wrap_type[w] in (_WRAP_CYLINDER, _WRAP_SPHERE):
                    self._sidesite[(t, int(m.wrap_objid[w]))] = int(m.wrap_prm[w])

    # --- static geometry --------------------------------------------------------------
    def geom_colour(self, g: int) -> np.ndarray:
        m = self.model
        mat = m.geom_matid[g]
        if mat >= 0:
            if m.mat_texid[mat].max() >= 0 and m.geom_type[g] == _G.mjGEOM_PLANE:
                return _rgba_u8(PLANE_COLOUR)
            return _rgba_u8(m.mat_rgba[mat])
        return _rgba_u8(m.geom_rgba[g])

    def geom_archetype(self, g: int):
        """The rerun primitive of geom ``g`` in its body's frame, or None (e.g. height fields)."""
        m = self.model
        size = m.geom_size[g].astype(float)
        pos = m.geom_pos[g].astype(float)
        quat = xyzw(m.geom_quat[g])
        colour = self.geom_colour(g)
        t = m.geom_type[g]
        common = dict(colors=[colour], fill_mode="solid")
        if t == _G.mjGEOM_BOX:
            return rr.Boxes3D(half_sizes=[size], centers=[pos], quaternions=[quat], **common)
        if t == _G.mjGEOM_PLANE:
            half = [size[0] or 1.0, size[1] or 1.0, PLANE_THICKNESS / 2]  # 0 = infinite in MuJoCo
            # The slab's top face is the plane.
            centre = pos + mujoco_rotate(m.geom_quat[g], np.array([0.0, 0.0, -PLANE_THICKNESS / 2]))
            return rr.Boxes3D(half_sizes=[half], centers=[centre], quaternions=[quat], **common)
        if t == _G.mjGEOM_CYLINDER:
            return rr.Cylinders3D(lengths=[2 * size[1]], radii=[size[0]], centers=[pos], quaternions=[quat], **common)
        if t == _G.mjGEOM_CAPSULE:
            # rerun's capsule runs from its origin along +z; MuJoCo's is centred.
            start = pos + mujoco_rotate(m.geom_quat[g], np.array([0.0, 0.0, -size[1]]))
            return rr.Capsules3D(lengths=[2 * size[1]], radii=[size[0]], translations=[start],
                                 quaternions=[quat], colors=[colour], fill_mode="solid")
        if t == _G.mjGEOM_SPHERE:
            return rr.Ellipsoids3D(half_sizes=[[size[0]] * 3], centers=[pos], quaternions=[quat], **common)
        if t == _G.mjGEOM_ELLIPSOID:
            return rr.Ellipsoids3D(half_sizes=[size], centers=[pos], quaternions=[quat], **common)
        if t == _G.mjGEOM_MESH:
            mesh = m.geom_dataid[g]
            v0, nv = m.mesh_vertadr[mesh], m.mesh_vertnum[mesh]
            f0, nf = m.mesh_faceadr[mesh], m.mesh_facenum[mesh]
            verts = m.mesh_vert[v0:v0 + nv].astype(float)
            verts = np.array([mujoco_rotate(m.geom_quat[g], v) for v in verts]) + pos
            return rr.Mesh3D(vertex_positions=verts, triangle_indices=m.mesh_face[f0:f0 + nf],
                             albedo_factor=colour)
        return None

    def log_static(self, rec: rr.RecordingStream, dynamic_colour: set[int] = frozenset()) -> list[str]:
        """Log every geom once (static) under its body; return the geom entity paths.

        Tendons get their width and (except those in ``dynamic_colour``, coloured per frame) their
        colour, static. Static data shadows temporal data in rerun, so a tendon coloured per
        frame must not have a static colour.
        """
        m = self.model
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        paths = []
        for g in range(m.ngeom):
            arch = self.geom_archetype(g)
            if arch is None:
                continue
            path = f"{self.body_paths[m.geom_bodyid[g]]}/{entity_name(m.geom(g).name, f'geom_{g}')}"
            rec.log(path, arch, static=True)
            paths.append(path)
        for t in self.spatial_tendons:
            colours = {} if t in dynamic_colour else {"colors": [_rgba_u8(m.tendon_rgba[t])]}
            rec.log(self.tendon_paths[t], rr.LineStrips3D.from_fields(radii=[self.tendon_radius(t)], **colours),
                    static=True)
        return paths

    def tendon_radius(self, t: int) -> float:
        """Drawn radius: the model's tendon width, scaled (WIRE_RADIUS_SCALE) to be visible."""
        name = self.model.tendon(t).name
        scale = next(v for k, v in WIRE_RADIUS_SCALE.items() if name.startswith(k))
        return float(self.model.tendon_width[t]) * scale

    # --- per frame -------------------------------------------------------------------
    def set_qpos(self, qpos: np.ndarray) -> None:
        m, d = self.model, self.data
        d.qpos[:] = qpos
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_tendon(m, d)

    def tendon_strips(self, t: int) -> list[np.ndarray]:
        """Tendon ``t``'s current path as strips (a pulley starts a new strip), arcs resampled."""
        d = self.data
        adr, num = d.ten_wrapadr[t], d.ten_wrapnum[t]
        pts = d.wrap_xpos.reshape(-1, 3)[adr:adr + num].copy()  # a live view: copy it
        obj = d.wrap_obj.reshape(-1)[adr:adr + num].copy()
        strips: list[np.ndarray] = []
        cur: list[np.ndarray] = []
        i = 0
        while i < num:
            if obj[i] == -2:  # pulley: end this branch
                if len(cur) >= 2:
                    strips.append(np.array(cur))
                cur = []
                i += 1
                continue
            if obj[i] >= 0 and i + 1 < num and obj[i + 1] == obj[i]:
                cur.extend(self._arc(t, int(obj[i]), pts[i], pts[i + 1]))
                i += 2
                continue
            cur.append(pts[i])
            i += 1
        if len(cur) >= 2:
            strips.append(np.array(cur))
        return strips

    def _arc(self, t: int, g: int, p0: np.ndarray, p1: np.ndarray) -> list[np.ndarray]:
        """Points from p0 to p1 on wrap geom ``g`` (cylinder: helix about its axis; sphere: great circle)."""
        m, d = self.model, self.data
        c = d.geom_xpos[g]
        rot = d.geom_xmat[g].reshape(3, 3)
        side = self._sidesite.get((t, g), -1)
        s = d.site_xpos[side] - c if side >= 0 else None
        if m.geom_type[g] == _G.mjGEOM_CYLINDER:
            q0, q1 = rot.T @ (p0 - c), rot.T @ (p1 - c)
            a0, a1 = math.atan2(q0[1], q0[0]), math.atan2(q1[1], q1[0])
            short = (a1 - a0 + math.pi) % (2 * math.pi) - math.pi
            options = [short, short - math.copysign(2 * math.pi, short)]
            if s is not None:  # the arc whose middle faces the side site
                sl = rot.T @ s
                options.sort(key=lambda da: -(math.cos(a0 + da / 2) * sl[0] + math.sin(a0 + da / 2) * sl[1]))
            da = options[0]
            n = max(2, int(math.ceil(abs(da) / ARC_STEP_RAD)) + 1)
            u = np.linspace(0.0, 1.0, n)
            r = 0.5 * (math.hypot(q0[0], q0[1]) + math.hypot(q1[0], q1[1]))
            ang = a0 + da * u
            local = np.column_stack([r * np.cos(ang), r * np.sin(ang), q0[2] + (q1[2] - q0[2]) * u])
            local[0], local[-1] = q0, q1
            return list(local @ rot.T + c)
        # sphere: slerp on the great circle through p0 and p1
        v0, v1 = p0 - c, p1 - c
        r = 0.5 * (np.linalg.norm(v0) + np.linalg.norm(v1))
        u0, u1 = v0 / np.linalg.norm(v0), v1 / np.linalg.norm(v1)
        omega = math.acos(float(np.clip(u0 @ u1, -1.0, 1.0)))
        if omega < 1e-9:
            return [p0, p1]
        n = max(2, int(math.ceil(omega / ARC_STEP_RAD)) + 1)
        u = np.linspace(0.0, 1.0, n)[:, None]
        pts = (np.sin((1 - u) * omega) * u0 + np.sin(u * omega) * u1) / math.sin(omega)
        return list(r * pts + c)

    def frames(self, qpos: np.ndarray) -> dict:
        """Per-frame columns for rows of generalized coordinates ``qpos`` (n, nq).

        Returns ``translation`` (n, nbody, 3), ``quaternion`` (n, nbody, 4, xyzw) for every body
        and ``strips[t]`` (a list of n lists of strips) for every spatial tendon.
        """
        qpos = np.atleast_2d(np.asarray(qpos, dtype=float))
        n = len(qpos)
        nb = self.model.nbody
        trans = np.empty((n, nb, 3))
        quat = np.empty((n, nb, 4))
        strips: dict[int, list[list[np.ndarray]]] = {t: [] for t in self.spatial_tendons}
        for k in range(n):
            self.set_qpos(qpos[k])
            trans[k] = self.data.xpos
            quat[k] = self.data.xquat
            for t in self.spatial_tendons:
                strips[t].append(self.tendon_strips(t))
        return {"translation": trans, "quaternion": xyzw(quat), "strips": strips}


def mujoco_rotate(quat_wxyz, v: np.ndarray) -> np.ndarray:
    out = np.zeros(3)
    mujoco.mju_rotVecQuat(out, np.asarray(v, dtype=float), np.asarray(quat_wxyz, dtype=float))
    return out


# --- SMA colour by temperature ------------------------------------------------------------
# Cold (martensite) steel grey -> yellow at A_s -> orange -> red at A_f and above.
def temperature_colours(temp_c: np.ndarray, cold_c: float, a_s_c: float, a_f_c: float) -> np.ndarray:
    """RGBA uint8 colours (n, 4) for temperatures in deg C."""
    stops_t = np.array([cold_c, 0.5 * (cold_c + a_s_c), a_s_c, 0.5 * (a_s_c + a_f_c), a_f_c])
    stops_t = np.maximum.accumulate(stops_t + np.arange(5) * 1e-6)  # strictly increasing
    stops_c = np.array([
        [150, 160, 185], [120, 150, 220], [250, 210, 60], [250, 130, 30], [220, 30, 30],
    ], dtype=float)
    temp_c = np.asarray(temp_c, dtype=float)
    rgb = np.column_stack([np.interp(temp_c, stops_t, stops_c[:, j]) for j in range(3)])
    rgb = np.where(np.isfinite(temp_c)[:, None], rgb, 128.0)
    return np.column_stack([np.round(rgb), np.full(len(temp_c), 255)]).astype(np.uint8)
