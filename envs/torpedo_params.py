"""Physical parameters of the generic torpedo AUV (Fossen's REMUS-100 model).

Every default is taken from T. I. Fossen's Python Vehicle Simulator,
``src/python_vehicle_simulator/vehicles/remus100.py`` (cybergalactic/PythonVehicleSimulator
@c717e07; line numbers in the comments), unless marked *ours*. Fossen works in NED/FRD axes;
this package uses world ENU-like axes (x east, y north, z up) and a body frame with x forward,
y to port (left), z up. Diagonal terms are the same in both conventions.

All quantities in SI units.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace


def _diag(*values: float) -> tuple[float, ...]:
    return tuple(float(v) for v in values)


@dataclass(frozen=True)
class TorpedoParams:
    """Rigid body, hydrodynamic and actuator parameters of the torpedo AUV.

    Vectors of 6 entries are ordered (surge x, sway y, heave z, roll, pitch, yaw) in the
    body frame. Use :meth:`replace` to change a few values: ``TorpedoParams().replace(mass=40)``.
    """

    # --- rigid body -----------------------------------------------------------------------
    length: float = 1.6
    """Hull length [m] (l.110)."""
    diameter: float = 0.19
    """Hull diameter [m] (l.111)."""
    rho: float = 1026.0
    """Sea-water density [kg/m^3] (l.83)."""
    mass: float = 31.03
    """Mass of the prolate-spheroid hull [kg] (l.151; the docstring's 31.9 kg is mass plus
    surge added mass)."""
    inertia: tuple[float, float, float] = (0.112, 4.03, 4.03)
    """Principal moments of inertia about the centre of gravity (roll, pitch, yaw) [kg m^2]
    (l.152-154). Set explicitly in PyBullet, which would otherwise box-approximate them."""
    cg_below_cb: float = 0.02
    """Distance of the centre of gravity below the centre of buoyancy [m] (r_bg, l.160). Makes
    the vehicle self-righting in roll and pitch."""

    # --- added mass and damping -------------------------------------------------------------
    added_mass: tuple[float, ...] = field(default=_diag(0.84, 29.4, 29.4, 0.034, 3.43, 3.43))
    """Diagonal added mass [kg, kg, kg, kg m^2, kg m^2, kg m^2] (Lamb's k-factors, l.163-181).
    Applied by scaling each body-frame force/torque component by m / (m + m_a)."""
    linear_damping: tuple[float, ...] = field(default=_diag(1.59, 3.02, 3.02, 0.59, 10.8, 7.45))
    """Diagonal linear damping [N s/m, ..., N m s/rad] (l.202-350): M_ii / T_i in surge, sway,
    heave (T = 20 s) and yaw (T_yaw = 1 s), 2 zeta omega M_ii in roll and pitch."""
    linear_damping_fade: tuple[float, ...] = field(default=_diag(3.0, 3.0, 0.0, 0.0, 0.0, 3.0))
    """Fade rate k_i of each linear damping term [s/m]: term i is multiplied by exp(-k_i U_r),
    U_r the speed through the water. Fossen fades surge and sway with k = 3 s/m, where
    quadratic drag and lift take over at speed (l.339-350). *ours*: yaw fades alike (Fossen
    keeps his 1 s yaw time constant at every speed): at speed the cross-flow integral damps
    the yaw (10 N m in the steady 45 deg turn, against 2.6 N m from the unfaded linear term),
    and the model lacks the hull's destabilising yaw moments (Munk moment, hull lift) that
    would offset a second damping term. It makes the 45 deg turn 19 % tighter (7.8 m instead of
    9.5 m); ``(3, 3, 0, 0, 0, 0)`` gives Fossen's damping. See ``docs/design.md``."""
    added_mass_coriolis_forces: bool = True
    """*ours*: keep the translational added-mass Coriolis forces, the force half of Fossen's
    C_A (Kirchhoff's ``w x (M_A v_r)``, with v_r the velocity through the water). Fossen's
    remus100.py zeroes them together with the Munk moment, their moment half (l.325-334);
    ``False`` does as he does. We keep them: they are the ideal-flow inertia of the added mass
    as the hull turns, and they carry no moment, so they cannot cause the yaw instability for
    which Fossen drops the Munk moment (which we drop too). They slow the 45 deg turn by 4 %
    and tighten it by 1 % (``bench/auv_physics.py``)."""
    hull_drag_area: float = 0.0119
    """C_D0 * S of the hull in surge [m^2]: Cd 0.42 on the frontal area = 0.056 * 0.213 m^2
    (l.144-148); 9.5 N at 1.25 m/s."""
    cross_flow_cd: float = 1.19
    """2-D cross-flow drag coefficient of the hull section (Hoerner; ``gnc.py:crossFlowDrag``).
    Integrated exactly along the hull for sway/yaw and heave/pitch."""

    # --- fins -----------------------------------------------------------------------------
    fin_area: float = 0.0133
    """Area of the rudder, the vertical fin pair [m^2]: 2 * S_fin, S_fin = 0.00665 m^2
    (l.190-200). Drag of a deflected fin: C_D = C_L(delta) * |delta| (Fossen's a*delta^2)."""
    fin_x: float = -0.8
    """Body-frame x of the rudder's centre of pressure [m] (l.190-200)."""
    fin_lift_slope: float = 0.5
    """Linear lift slope dC_L/d(alpha) of the rudder [1/rad] (CL_delta_r, l.190-200)."""
    fin_cross_flow: float = 1.0
    """*ours*: non-linear cross-flow lift term of a low-aspect-ratio fin (Whicker & Fehlner):
    C_L = a*alpha + (C_Dc/AR)*alpha*|alpha| with C_Dc ~ 0.8 and an effective aspect ratio ~ 2
    (hull as reflection plane). Fossen's linear model holds only to ~15 deg; this one holds to
    the fins' 45 deg swing (low-AR fins stall late). See the README's design notes."""
    fin_max_angle_deg: float = 45.0
    """Fin swing limit [deg] (HoloOcean's torpedo, control scheme 0)."""
    fin_time_constant: float = 0.1
    """First-order time constant of the fin servos [s] (T_delta, l.125-200)."""

    # --- propeller --------------------------------------------------------------------------
    prop_diameter: float = 0.14
    """Propeller diameter [m] (l.127)."""
    prop_max_rpm: float = 1525.0
    """Maximum shaft speed [rpm] (l.128); 104.6 N bollard thrust after thrust deduction."""
    prop_time_constant: float = 1.0
    """First-order time constant of the shaft speed [s] (T_n, l.129)."""
    prop_kt0: float = 0.4566
    """Thrust coefficient K_T at advance ratio J = 0 (Wageningen fit, l.283-319)."""
    prop_kt_slope: float = (0.4566 - 0.1798) / 0.6632
    """-dK_T/dJ, linear in J from 0.4566 at J = 0 to 0.1798 at J = 0.6632 (l.283-319)."""
    wake_fraction: float = 0.056
    """Advance speed V_a = (1 - w) * u_r with w = 0.056 (V_a = 0.944 U, l.283-319)."""
    thrust_deduction: float = 0.1
    """Thrust deduction factor t: effective thrust (1 - t) * T (l.283-319)."""
    reverse_thrust_factor: float = 0.5
    """*ours*: reverse thrust is this fraction of forward thrust at the same shaft speed and
    advance ratio (K_T(J) with J from the astern speed). Fossen's reverse thrust keeps the
    bollard K_T0 at every speed (l.316-318), which makes the vehicle faster astern than ahead;
    a real propeller loses roughly half its thrust in reverse. With the same hull drag both
    ways (Fossen's one C_D0), 50 % astern thrust makes 1.46 m/s, 81 % of the 1.81 m/s ahead:
    not the 71 % of half the thrust, as astern runs at a lower advance ratio. There is no
    astern drag coefficient for this hull to de-rate it further."""

    # --- depth keeping (part of the vehicle, not of the policy) ------------------------------
    depth_natural_freq: float = 2.0
    """*ours*: natural frequency of the depth-keeping loop [rad/s] (critically damped PD on
    the heave force, using the heave mass m + m_a,z)."""
    depth_max_force: float = 60.0
    """*ours*: saturation of the depth-keeping heave force [N]."""

    def replace(self, **changes: object) -> TorpedoParams:
        """Return a copy with ``changes`` applied; unknown names raise a ``TypeError``."""
        known = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - known)
        if unknown:
            raise TypeError(f"unknown TorpedoParams field(s) {unknown}; valid: {sorted(known)}")
        return replace(self, **changes)
