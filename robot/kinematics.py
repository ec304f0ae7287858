"""Kinematics of a 5-axis articulated welding arm with a bent (swan-neck) torch.

Joints (all revolute, radians)::

    q1  waist        about the base z axis (azimuth of the arm plane)
    q2  shoulder     elevation of the upper arm above horizontal, in the arm plane
    q3  elbow        forearm angle relative to the upper arm
    q4  wrist pitch  flange axis angle relative to the forearm
    q5  wrist roll   about the flange axis

q2, q3 and q4 are parallel pitch axes, so the wrist's flange axis ``a`` always
lies in the vertical arm plane. A straight torch along ``a`` would leave the
arm with only four independent tool-axis coordinates; the torch is therefore
bent by ``bend`` (welding torches are: 22 deg and 45 deg necks are the common
ones), and rolling q5 swings the torch axis ``d`` on a cone of half-angle
``bend`` about ``a``. That gives the five constraints of a welding task, tip
position (3) and torch axis (2), with the rotation about the torch axis left
free, in closed form:

    B  = p - tip_length * d                   (bend point, lies in the arm plane)
    q1 = atan2(B_y, B_x)            (or + pi: arm reaching over its back)
    a  = cos(phi) e_r + sin(phi) e_z with a . d = cos(bend)      (two roots in phi)
    W  = B - (flange + neck) * a              (wrist pitch centre)
    q2, q3 = planar two-link solution for W   (elbow up / down)
    q4 = phi - q2 - q3
    q5 = atan2(d . v, d . u)                  (u, v: frame about a)

which is reachable iff ``|d . n| <= sin(bend)`` (n: arm-plane normal), the
wrist centre lies within the two-link annulus, and the joints are within limits.
Up to eight solutions exist; :meth:`Arm.inverse` returns the one within limits
nearest to a seed (the current joints), which is what keeps a controller on one
branch along a path.

Geometry and limits: the TAL Brabo's datasheet figures were not available to
us, so :data:`BRABO_LIKE` uses plausible values for a 5-axis arm of its class
(about 0.75 m reach, 1 m/s class joint speeds); they are parameters, not facts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Arm", "ArmGeometry", "BRABO_LIKE", "IKFailure"]

_TAU = 2.0 * math.pi


class IKFailure(ValueError):
    """No joint solution within limits; ``reason`` names the first obstacle."""


def _deg(*v: float) -> tuple[float, ...]:
    return tuple(math.radians(x) for x in v)


@dataclass(frozen=True)
class ArmGeometry:
    """Link lengths (m), torch bend (rad), joint limits (rad) and joint speed limits (rad/s).

    base_height: shoulder axis above the base plane; shoulder_offset: shoulder
    axis in front of the waist axis; upper_arm, forearm: shoulder->elbow,
    elbow->wrist; flange: wrist pitch axis -> tool flange; neck: flange -> torch
    bend along the flange axis; tip_length: bend -> contact tip along the torch
    axis (includes the wire stick-out).
    """

    base_height: float = 0.30
    shoulder_offset: float = 0.05
    upper_arm: float = 0.30
    forearm: float = 0.28
    flange: float = 0.06
    neck: float = 0.08
    tip_length: float = 0.12
    bend: float = math.radians(45.0)
    lower: tuple[float, ...] = _deg(-170.0, -45.0, -160.0, -130.0, -350.0)
    upper: tuple[float, ...] = _deg(170.0, 150.0, 160.0, 130.0, 350.0)
    max_speed: tuple[float, ...] = _deg(120.0, 120.0, 150.0, 240.0, 360.0)
    home: tuple[float, ...] = _deg(0.0, 60.0, -100.0, -5.0, 180.0)

    @property
    def n_joints(self) -> int:
        return 5

    @property
    def reach(self) -> float:
        """Longest distance from the shoulder axis to the tip, m (the workspace bound)."""
        return self.upper_arm + self.forearm + self.flange + self.neck + self.tip_length


BRABO_LIKE = ArmGeometry()


@dataclass(frozen=True)
class Arm:
    """Forward and inverse kinematics of an :class:`ArmGeometry` (numpy, float64)."""

    geometry: ArmGeometry = field(default_factory=ArmGeometry)

    # Four read-only views of the geometry as arrays: one line each, nothing to fold.
    @property
    def lower(self) -> np.ndarray:
        return np.asarray(self.geometry.lower)

    @property
    def upper(self) -> np.ndarray:
        return np.asarray(self.geometry.upper)

    @property
    def max_speed(self) -> np.ndarray:
        return np.asarray(self.geometry.max_speed)

    @property
    def home(self) -> np.ndarray:
        return np.asarray(self.geometry.home)

    def within_limits(self, q, tol: float = 1e-9) -> bool:
        g = self.geometry
        return all(lo - tol <= float(x) <= hi + tol for x, lo, hi in zip(q, g.lower, g.upper))

    # ------------------------------------------------------------------ FK
    def frames(self, q) -> dict[str, np.ndarray]:
        """Points of the chain (shoulder, elbow, wrist, flange, bend, tip: (3,) each)
        and the flange axis ``a`` and torch axis ``d`` (unit (3,))."""
        g = self.geometry
        q1, q2, q3, q4, q5 = (float(v) for v in q)
        e_r = np.array([math.cos(q1), math.sin(q1), 0.0])
        e_z = np.array([0.0, 0.0, 1.0])

        def plane(r: float, z: float) -> np.ndarray:
            return r * e_r + z * e_z

        shoulder = plane(g.shoulder_offset, g.base_height)
        elbow = shoulder + plane(g.upper_arm * math.cos(q2), g.upper_arm * math.sin(q2))
        wrist = elbow + plane(g.forearm * math.cos(q2 + q3), g.forearm * math.sin(q2 + q3))
        phi = q2 + q3 + q4
        a, u, v = _flange_frame(e_r, e_z, phi)
        flange = wrist + g.flange * a
        bend = flange + g.neck * a
        d = math.cos(g.bend) * a + math.sin(g.bend) * (math.cos(q5) * u + math.sin(q5) * v)
        tip = bend + g.tip_length * d
        return {"shoulder": shoulder, "elbow": elbow, "wrist": wrist, "flange": flange,
                "bend": bend, "tip": tip, "a": a, "d": d}

    def forward(self, q) -> tuple[np.ndarray, np.ndarray]:
        """Tip position (3,) m and torch axis (3,) unit for joints ``q`` (5,)."""
        f = self.frames(q)
        return f["tip"], f["d"]

    def forward_batch(self, qs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N,5) joints -> (N,3) tips, (N,3) torch axes."""
        out = [self.forward(q) for q in np.asarray(qs)]
        return np.array([o[0] for o in out]), np.array([o[1] for o in out])

    # ------------------------------------------------------------------ IK
    def solutions(self, position, tool_dir, seed=None) -> list[np.ndarray]:
        """Every IK solution within joint limits (q5 taken nearest the seed mod 2 pi)."""
        return self._solve(position, tool_dir, seed)[0]

    def _solve(self, position, tool_dir, seed) -> tuple[list[np.ndarray], str]:
        # Scalar arithmetic on the vectors' components: the servo loop solves this every
        # period, and NumPy's per-call overhead on 3-vectors was most of its cost.
        g = self.geometry
        px, py, pz = (float(v) for v in np.asarray(position, dtype=np.float64).reshape(3))
        dx, dy, dz = (float(v) for v in np.asarray(tool_dir, dtype=np.float64).reshape(3))
        dn = math.sqrt(dx * dx + dy * dy + dz * dz)
        dx, dy, dz = dx / dn, dy / dn, dz / dn
        seed = self.home if seed is None else np.asarray(seed, dtype=np.float64)
        seed0, seed4 = float(seed[0]), float(seed[4])
        bx, by, bz = px - g.tip_length * dx, py - g.tip_length * dy, pz - g.tip_length * dz
        r_xy = math.hypot(bx, by)
        if r_xy < 1e-9:  # bend point on the waist axis: q1 is free, keep the seed's
            q1_options = [seed0]
        else:
            q1 = math.atan2(by, bx)
            q1_options = [q1, q1 + math.pi]
        out: list[np.ndarray] = []
        reasons: list[str] = []
        cb = math.cos(g.bend)
        reach = g.flange + g.neck
        L2, L3 = g.upper_arm, g.forearm
        for q1 in q1_options:
            q1 = _wrap_near(q1, seed0)
            c1, s1 = math.cos(q1), math.sin(q1)
            A, C = dx * c1 + dy * s1, dz          # the torch axis along e_r and e_z
            R = math.hypot(A, C)
            if R < cb - 1e-12 or R < 1e-12:
                reasons.append("torch direction too far out of the arm plane for this wrist")
                continue
            psi = math.atan2(C, A)
            delta = math.acos(min(1.0, cb / R))
            for phi in {psi + delta, psi - delta} if delta > 1e-12 else {psi}:
                cphi, sphi = math.cos(phi), math.sin(phi)
                # flange axis a = cos(phi) e_r + sin(phi) e_z; wrist centre W = B - reach a
                wx, wy, wz = bx - reach * cphi * c1, by - reach * cphi * s1, bz - reach * sphi
                r = wx * c1 + wy * s1 - g.shoulder_offset
                z = wz - g.base_height
                D = (r * r + z * z - L2 * L2 - L3 * L3) / (2.0 * L2 * L3)
                if abs(D) > 1.0 + 1e-12:
                    reasons.append("wrist centre out of reach" if D > 0 else "wrist centre too close to the shoulder")
                    continue
                D = max(-1.0, min(1.0, D))
                for q3 in {math.acos(D), -math.acos(D)}:
                    q2 = math.atan2(z, r) - math.atan2(L3 * math.sin(q3), L2 + L3 * math.cos(q3))
                    q4 = phi - q2 - q3
                    if g.bend > 1e-12:
                        # u = -sin(phi) e_r + cos(phi) e_z, v = e_r x e_z
                        q5 = math.atan2(dx * s1 - dy * c1, -sphi * (dx * c1 + dy * s1) + cphi * dz)
                    else:
                        q5 = seed4
                    q = self._into_limits_list([q1, _wrap(q2), _wrap(q3), _wrap(q4), _wrap_near(q5, seed4)])
                    if q is None:
                        reasons.append("joint limit")
                        continue
                    out.append(np.array(q))
        return out, ("" if out else _first_reason(reasons))

    def inverse(self, position, tool_dir, seed=None) -> np.ndarray:
        """The solution within limits nearest to ``seed`` (5,); raises IKFailure."""
        seed_q = self.home if seed is None else np.asarray(seed, dtype=np.float64)
        sols, reason = self._solve(position, tool_dir, seed_q)
        if not sols:
            raise IKFailure(reason)
        if len(sols) == 1:
            return sols[0]
        weights = np.array([1.0, 1.0, 1.0, 0.5, 0.2])  # prefer moving the wrist over the arm
        costs = [float(np.sum(weights * (s - seed_q) ** 2)) for s in sols]
        return sols[int(np.argmin(costs))]

    def _into_limits_list(self, q: list[float]) -> list[float] | None:
        """:meth:`_into_limits` on a list of floats (the IK's inner loop)."""
        lo, hi = self.geometry.lower, self.geometry.upper
        for i in range(5):
            if q[i] < lo[i] - 1e-9 and q[i] + _TAU <= hi[i] + 1e-9:
                q[i] += _TAU
            elif q[i] > hi[i] + 1e-9 and q[i] - _TAU >= lo[i] - 1e-9:
                q[i] -= _TAU
            if not (lo[i] - 1e-9 <= q[i] <= hi[i] + 1e-9):
                return None
        return q

    def _into_limits(self, q: np.ndarray) -> np.ndarray | None:
        """Shift revolute joints by 2 pi where that brings them within limits."""
        lo, hi = self.geometry.lower, self.geometry.upper
        q = q.copy()
        for i in range(5):
            if q[i] < lo[i] - 1e-9 and q[i] + _TAU <= hi[i] + 1e-9:
                q[i] += _TAU
            elif q[i] > hi[i] + 1e-9 and q[i] - _TAU >= lo[i] - 1e-9:
                q[i] -= _TAU
        return q if self.within_limits(q) else None

    def default_tool_dir(self, position) -> np.ndarray:
        """A torch axis reachable almost everywhere: pointing down, tilted towards the base."""
        p = np.asarray(position, dtype=np.float64)
        r = math.hypot(p[0], p[1])
        e_r = np.array([p[0] / r, p[1] / r, 0.0]) if r > 1e-9 else np.array([1.0, 0.0, 0.0])
        d = -np.array([0.0, 0.0, 1.0]) * math.cos(math.radians(15)) - e_r * math.sin(math.radians(15))
        return d / np.linalg.norm(d)


_REASON_ORDER = ("joint limit", "wrist centre out of reach", "wrist centre too close to the shoulder",
                 "torch direction too far out of the arm plane for this wrist", "no solution")


def _first_reason(reasons: list[str]) -> str:
    for r in _REASON_ORDER:
        if r in reasons:
            return r
    return "no solution"


def _flange_frame(e_r: np.ndarray, e_z: np.ndarray, phi: float):
    a = math.cos(phi) * e_r + math.sin(phi) * e_z
    u = -math.sin(phi) * e_r + math.cos(phi) * e_z
    v = np.array([e_r[1], -e_r[0], 0.0])   # a x u = e_r x e_z for any phi
    return a, u, v


def _wrap(x: float) -> float:
    return (x + math.pi) % _TAU - math.pi


def _wrap_near(x: float, ref: float) -> float:
    """x + k 2 pi nearest to ref."""
    return x + _TAU * round((ref - x) / _TAU)
