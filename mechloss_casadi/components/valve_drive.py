"""Valve drive between cam and valve: layouts (direct acting, finger follower, rocker arm, OHV pushrod),
lever kinematics and inertia, pivot (rocker-shaft) friction and the roller-pin bearing.

The cam drives a follower with lift h_c; the valve moves h_v = r·h_c, r the rocker (kinematic) ratio
L_v/L_c of the arm (1 for direct acting). Virtual work across a rigid, massless lever gives the cam-side
force F_c = r·F_v for the valve-side force F_v; the arm's inertia I_r about its pivot (angle θ = h_c/L_c)
and the cam-side translating masses (lifter, pushrod) add the kinetic energy ½(m_c + I_r/L_c²)ḣ_c², i.e. a
valve-side mass (m_c + I_r/L_c²)/r². The oscillating arm's cam contact is treated as the equivalent
translating follower (flat pad or roller); the arc of the pad adds terms of order (h_c/L_c)² (≈ 4 % at
h_c = 6 mm, L_c = 30 mm), which are neglected.

Pivot reaction per unit cam load (arm rigid, forces parallel): centre pivot (rocker arm, OHV rocker, cam
or pushrod and valve on opposite sides) R = F_c + F_v = F_c(1 + 1/r); end pivot (finger follower, cam
between pivot and valve) R = F_c − F_v = F_c(1 − 1/r). The pivot slides at the arm's angular speed θ̇ =
ḣ_c/L_c on its friction radius r_p: P = μ_p·R·r_p·|θ̇| (Coulomb, the oscillating pivot runs in boundary /
mixed lubrication).

Roller pin: the roller turns on its pin at ω_f = v_roll/R_f; the pin bearing's friction torque is
μ_pin·F·r_pin (rolling-bearing catalogue form, load F on the roller, r_pin the bore radius), so
P_pin = μ_pin·F·(r_pin/R_f)·v_roll.

Rotating bucket (flat tappet whose axis is offset by e from the cam lobe's mid-plane, along the camshaft):
the cam's friction acts along the sliding direction x on the line contact y ∈ [e − L/2, e + L/2] (L the cam
width, y from the tappet axis) and turns the tappet (Willermet, Pieprzak & Dailey, J. Tribol. 112 (1990)
655: the rotation lowers the friction mainly by the partial rolling it creates). A tappet turning at ω_t
moves its surface at ω_t·y in x, so the sliding speed is v_s − ω_t·y and changes sign at y* = v_s/ω_t. With
friction of uniform magnitude along the line (the limiting-shear / asperity regime of the tappet, [T18
Eqs 39–41]) and no resisting torque (bore and spring drag neglected: an upper bound of the rotation), the
moment balance ∫ sign(v_s − ω_t y)·y dy = 0 gives y*² = ((e − L/2)² + (e + L/2)²)/2 = e² + L²/4, i.e. the
tappet surface at the lobe's mid-plane moves at the fraction f = ω_t e/v_s = e/√(e² + L²/4) of the sliding
speed (0 for a centred lobe, → 1 for a point contact): the entrainment speed gains ½f·v_s. The dissipated
power F·v is the line mean of |v_s − ω_t y|: with a = (e − L/2)/y*, b = (e + L/2)/y* (a < 1 < b) the sliding
speed becomes s·v_s, s = ((1 − a)² + (b − 1)²)/(2(b − a)) (1 at e = 0). The y-component ω_t·x_a of the
sliding at the contact point x_a = h′ is neglected (as the T18 line contact at the tappet's x_a).
"""

from __future__ import annotations

from ..smooth import smooth_max, smooth_min

LAYOUTS = ("direct", "finger_follower", "rocker_arm", "ohv_pushrod")
LEVER_LAYOUTS = LAYOUTS[1:]

#: Coulomb coefficient of the roller-pin bearing μ_pin referred to the pin (bore) radius, by bearing type
PIN_FRICTION = {
    "needle": 0.0025,   # Schaeffler/INA and Koyo catalogues: needle roller and cage 0.002–0.003; SKF 0.0025
    "plain": 0.015,     # lubricated plain bush, hydrodynamic/mixed 0.01–0.02 (Koyo catalogue, plain bearings)
    "none": 0.0,        # T18 §6.2: no pin loss
}
PIN_FRICTION_SOURCE = ("needle 0.002–0.003 (needle roller and cage assemblies, Schaeffler/INA, Koyo; SKF "
                       "general catalogue μ = 0.0025 for needle roller bearings); plain bush 0.01–0.02 (Koyo, "
                       "plain bearings); none = T18 §6.2")


def pivot_reaction_factor(layout: str, ratio: float) -> float:
    """Pivot load per unit cam-contact load R/F_c [-]: 1 + 1/r (centre pivot), 1 − 1/r (end pivot), 0 (none)."""
    if layout in ("rocker_arm", "ohv_pushrod"):
        return 1.0 + 1.0 / ratio
    if layout == "finger_follower":
        return 1.0 - 1.0 / ratio
    return 0.0


def valve_side_mass(valve: float, spring: float, follower: float, pushrod: float, arm_inertia: float,
                    cam_arm: float, ratio: float, layout: str) -> float:
    """Mass on the valve acceleration [kg] [T18 Eq. A.24 extended to a lever].

    m = m_v + m_s/2 + m_f (direct: the bucket moves with the valve); lever layouts
    m = m_v + m_s/2 + (m_f + m_p + I_r/L_c²)/r² with m_f the cam-side lifter, m_p the pushrod [kg],
    I_r [kg·m²] about the pivot, L_c [m] the cam-side arm (kinetic energy reduced to the valve).
    """
    if layout == "direct":
        return valve + 0.5 * spring + follower
    return valve + 0.5 * spring + (follower + pushrod + arm_inertia / cam_arm**2) / ratio**2


def pivot_power(load, cam_lift_speed, coefficient: float, radius: float, cam_arm: float, factor: float):
    """Pivot friction power μ_p·(factor·F_c)·r_p·|ḣ_c|/L_c [W]; ``load`` F_c [N], ``cam_lift_speed`` |ḣ_c| [m/s]."""
    return coefficient * factor * load * radius * cam_lift_speed / cam_arm


def pin_power(load, rolling_speed, coefficient: float, pin_radius: float, roller_radius: float):
    """Roller-pin bearing power μ_pin·F·(r_pin/R_f)·|v_roll| [W]; ``load`` F [N], ``rolling_speed`` [m/s]."""
    return coefficient * load * (pin_radius / roller_radius) * rolling_speed


def roller_slip(rolling_speed, dt, pin_torque, traction_limit, inertia: float, radius: float, xp, width: float):
    """Roller angular speed ω_f and slip speed when the contact traction cannot keep the roller rolling.

    Explicit step over the (periodic) cam-angle samples, rows of ``rolling_speed`` (n, z) = the roller's
    no-slip angular speed ω_r = v_roll/R_f [rad/s]; ``dt`` the time step [s]; ``pin_torque`` T_p = μ_pin F r_pin
    [N·m] and ``traction_limit`` F_max [N] (n, z). Per step the contact supplies the traction that would make
    the roller roll at the next sample, F = (I_f(ω_r,i+1 − ω_f,i)/dt + T_p)/R_f, limited to ±F_max
    (`smooth.smooth_min/max` of width ``width`` [N]), and ω_f,i+1 = ω_f,i + dt(R_f F − T_p)/I_f
    (I_f dω_f/dt = R_f F − T_p). Start: rolling at the first sample (the base circle, where an unloaded roller
    free-wheels). Returns (ω_f, F, v_slip = R_f(ω_r − ω_f)), each (n, z).
    """
    n = rolling_speed.shape[0]
    row = lambda a, i: a[i:i + 1, :]  # noqa: E731
    omega = [row(rolling_speed, 0)]
    force = []
    for i in range(n):  # time steps of the roller ODE (sequential by nature)
        need = (inertia * (row(rolling_speed, (i + 1) % n) - omega[i]) / dt + row(pin_torque, i)) / radius
        limit = row(traction_limit, i)
        f = smooth_min(smooth_max(need, -limit, width), limit, width)
        force.append(f)
        if i + 1 < n:
            omega.append(omega[i] + dt * (radius * f - row(pin_torque, i)) / inertia)
    omega_f, traction = xp.vstack(omega), xp.vstack(force)
    return omega_f, traction, radius * (rolling_speed - omega_f)


def bucket_rotation(offset: float, cam_width: float) -> tuple[float, float]:
    """(f, s) of a free-running bucket with its axis offset by ``offset`` [m] from a lobe of width ``cam_width``
    [m]: tappet surface speed at the lobe's mid-plane f = e/√(e² + L²/4) and the line-mean sliding speed s,
    both per unit cam sliding speed v_s (module docstring)."""
    neutral = (offset**2 + 0.25 * cam_width**2) ** 0.5
    a, b = (offset - 0.5 * cam_width) / neutral, (offset + 0.5 * cam_width) / neutral
    return offset / neutral, ((1.0 - a) ** 2 + (b - 1.0) ** 2) / (2.0 * (b - a))
