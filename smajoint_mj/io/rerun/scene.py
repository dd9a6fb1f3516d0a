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

Only :mod:`smajoint_mj.io.rerun.log` imports this module (rerun is loaded on demand).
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
        pts = d.wrap_xpos.reshape(-1, 3)[adr:adr + num][None].copy()  # a live view: copy it
        obj = tuple(int(o) for o in d.wrap_obj.reshape(-1)[adr:adr + num])
        return [s[0] for s in self._strips(t, obj, pts, d.geom_xpos[None], d.geom_xmat[None], d.site_xpos[None])]

    def _strips(self, t: int, obj: tuple, pts, geom_xpos, geom_xmat, site_xpos) -> list[np.ndarray]:
        """Strips (each (m, k, 3)) of tendon ``t`` for m frames sharing one wrap sequence ``obj``.

        ``pts`` (m, num, 3) are MuJoCo's path points; two consecutive points on the same geom are
        the tangent points of a wrapped arc, resampled in between; -2 (a pulley) ends a strip.
        """
        strips: list[np.ndarray] = []
        cur: list[np.ndarray] = []
        i, num = 0, len(obj)
        while i < num:
            if obj[i] == -2:
                if sum(c.shape[1] for c in cur) >= 2:
                    strips.append(np.concatenate(cur, axis=1))
                cur = []
                i += 1
                continue
            if obj[i] >= 0 and i + 1 < num and obj[i + 1] == obj[i]:
                g = obj[i]
                side = self._sidesite.get((t, g), -1)
                s = site_xpos[:, side] if side >= 0 else None
                cur.append(self._arcs(g, pts[:, i], pts[:, i + 1], geom_xpos[:, g],
                                      geom_xmat[:, g].reshape(-1, 3, 3), s))
                i += 2
                continue
            cur.append(pts[:, i:i + 1])
            i += 1
        if sum(c.shape[1] for c in cur) >= 2:
            strips.append(np.concatenate(cur, axis=1))
        return strips

    def _arcs(self, g: int, p0, p1, c, rot, side) -> np.ndarray:
        """(m, k, 3) points from p0 to p1 (m, 3) around wrap geom ``g``, for m frames at once.

        Cylinder: a helix about its axis, the way round whose middle faces the side site (the
        shorter one without a side site); sphere: the great circle (the longer way if the side
        site is behind the shorter one).
        """
        if self.model.geom_type[g] == _G.mjGEOM_CYLINDER:
            q0 = np.einsum("mji,mj->mi", rot, p0 - c)  # into the geom frame: R^T (p - c)
            q1 = np.einsum("mji,mj->mi", rot, p1 - c)
            a0, a1 = np.arctan2(q0[:, 1], q0[:, 0]), np.arctan2(q1[:, 1], q1[:, 0])
            short = (a1 - a0 + np.pi) % (2 * np.pi) - np.pi
            da = short
            if side is not None:
                sl = np.einsum("mji,mj->mi", rot, side - c)
                long = short - np.copysign(2 * np.pi, short)

                def facing(d):
                    return np.cos(a0 + d / 2) * sl[:, 0] + np.sin(a0 + d / 2) * sl[:, 1]

                da = np.where(facing(long) > facing(short), long, short)
            n = max(2, int(math.ceil(np.abs(da).max() / ARC_STEP_RAD)) + 1)
            u = np.linspace(0.0, 1.0, n)[None, :]
            r = 0.5 * (np.hypot(q0[:, 0], q0[:, 1]) + np.hypot(q1[:, 0], q1[:, 1]))[:, None]
            ang = a0[:, None] + da[:, None] * u
            local = np.stack([r * np.cos(ang), r * np.sin(ang), q0[:, 2:3] + (q1[:, 2:3] - q0[:, 2:3]) * u], axis=-1)
            out = np.einsum("mij,mpj->mpi", rot, local) + c[:, None, :]
            out[:, 0], out[:, -1] = p0, p1
            return out
        # sphere
        v0, v1 = p0 - c, p1 - c
        n0, n1 = np.linalg.norm(v0, axis=1), np.linalg.norm(v1, axis=1)
        u0, u1 = v0 / n0[:, None], v1 / n1[:, None]
        omega = np.arccos(np.clip(np.einsum("mi,mi->m", u0, u1), -1.0, 1.0))
        if side is not None:  # the side site behind the short arc's middle: go the long way
            mid = u0 + u1
            behind = np.einsum("mi,mi->m", mid, side - c) < 0
            omega = np.where(behind, 2 * np.pi - omega, omega)
        omega = np.maximum(omega, 1e-9)
        n = max(2, int(math.ceil(omega.max() / ARC_STEP_RAD)) + 1)
        # rotate u0 towards u1 in their plane: w is u1's part orthogonal to u0
        w = u1 - np.einsum("mi,mi->m", u0, u1)[:, None] * u0
        wn = np.linalg.norm(w, axis=1)
        w = np.where(wn[:, None] > 1e-12, w / np.maximum(wn, 1e-12)[:, None], 0.0)
        ang = omega[:, None] * np.linspace(0.0, 1.0, n)[None, :]
        r = 0.5 * (n0 + n1)[:, None, None]
        out = r * (np.cos(ang)[..., None] * u0[:, None] + np.sin(ang)[..., None] * w[:, None]) + c[:, None, :]
        out[:, 0], out[:, -1] = p0, p1
        return out

    def frames(self, qpos: np.ndarray) -> dict:
        """Per-frame columns for rows of generalized coordinates ``qpos`` (n, nq).

        Returns ``translation`` (n, nbody, 3), ``quaternion`` (n, nbody, 4, xyzw) for every body
        and ``strips[t]`` (a list of n lists of strips) for every spatial tendon. The kinematics
        run frame by frame; the arcs are resampled for all frames with the same wrap sequence at once.
        """
        qpos = np.atleast_2d(np.asarray(qpos, dtype=float))
        m, d = self.model, self.data
        n = len(qpos)
        trans = np.empty((n, m.nbody, 3))
        quat = np.empty((n, m.nbody, 4))
        geom_xpos, geom_xmat = np.empty((n, m.ngeom, 3)), np.empty((n, m.ngeom, 9))
        site_xpos = np.empty((n, m.nsite, 3))
        nwrap = d.wrap_xpos.reshape(-1, 3).shape[0]
        wrap_xpos = np.empty((n, nwrap, 3))
        wrap_obj = np.empty((n, nwrap), dtype=int)
        wrapadr = np.empty((n, m.ntendon), dtype=int)
        wrapnum = np.empty((n, m.ntendon), dtype=int)
        for k in range(n):
            self.set_qpos(qpos[k])
            trans[k], quat[k] = d.xpos, d.xquat
            geom_xpos[k], geom_xmat[k], site_xpos[k] = d.geom_xpos, d.geom_xmat, d.site_xpos
            wrap_xpos[k], wrap_obj[k] = d.wrap_xpos.reshape(-1, 3), d.wrap_obj.reshape(-1)
            wrapadr[k], wrapnum[k] = d.ten_wrapadr, d.ten_wrapnum
        strips: dict[int, list] = {}
        for t in self.spatial_tendons:
            per_frame: list = [None] * n
            groups: dict[tuple, list[int]] = {}
            for k in range(n):
                a, num = wrapadr[k, t], wrapnum[k, t]
                groups.setdefault((a, tuple(wrap_obj[k, a:a + num])), []).append(k)
            for (a, obj), ks in groups.items():
                idx = np.array(ks)
                got = self._strips(t, obj, wrap_xpos[idx, a:a + len(obj)], geom_xpos[idx], geom_xmat[idx],
                                   site_xpos[idx])
                for j, k in enumerate(ks):
                    per_frame[k] = [s[j] for s in got]
            strips[t] = per_frame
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
