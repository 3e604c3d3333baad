"""Fair baseline of the map and export benchmarks: the six raw component powers of the whole engine written
out from the paper's formulas in plain numpy, vectorised over points × angles × cylinders at once.

What a competent numpy user writes instead of this package (issue 17): no package function is called per
point. The engine *data* that do not depend on the operating point are tabulated once (`engine_tables`,
outside the timing): crank angles of each cylinder, bearing dimensions (Table 4 rules), the cam contact
geometry per cam angle (lift, lift acceleration, pressure-angle cosine, equivalent radius, sliding and
entrainment speeds per rad/s, valve-open weight) — as a user tabulates a cam profile once — and the oil's
viscosity per point (Vogel fit). Everything per point is below: crank slider (Heywood 1988 §2.2), ring pack
and skirt [T18 Eqs 5–17], Ocvirk bearings [T18 Eqs 18–23] (ε by a vectorised Newton, `ocvirk_eccentricity`),
flat-tappet cam contact [T18 Eqs 24–42, A.24–A.26] with the Greenwood–Tripp F₂ in closed form (erfc) and
F₅/₂ interpolated in a table of the parabolic-cylinder form F_n(λ) = Γ(n+1)/√(2π)·e^{−λ²/4}·D_{−n−1}(λ)
(Abramowitz & Stegun 19.5.3; not the package's quadrature), coolant, oil (closed form, Eqs 58–59) and fuel
pumps [T18 Eqs 48–64].

Regularisations are the model's documented ones written out (|F| = √(F_x² + F_y² + 1 N²), |v| = √(v² + w²) −
w, the smooth max/min of the Stribeck curve and the film shear, the cam load gate), so the outputs agree to
rounding except the valve train (F₅/₂ by another method, ~1e-8) and the oil pump (closed form against the
model's smooth relief valve, 1.5e-2, see `RTOL`). Only the options of the reference engine are written out; others are
refused by name (`engine_tables`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import erfc, gamma, pbdv

from mechloss_casadi.components.valvetrain import contact_geometry, open_weight

#: mechanism crankcase pressure [Pa] (the model's `main_bearing_loads` default) and |F| width [N]
P_MECH, W_FORCE = 1e5, 1.0
W_SPEED, W_PRESSURE = 1e-3, 1e3          # m/s, Pa (the model's smoothing widths)
W_MIN = 1e-12                            # Ocvirk load-number floor of the model
#: relative tolerance per output (piston, bearings, valve train, coolant, oil, fuel pump). Oil pump: the model's
#: smooth relief valve passes flow around its cracking pressure, so at map points whose closed-form Δp sits at
#: or just below Δp_max (n2500_l25, n3000_l100) its power is up to 1.3 % below the closed form's sharp min
#: (9.5e-3 of the largest oil-pump power over the 28 points)
RTOL = (1e-9, 1e-9, 1e-7, 1e-9, 1.5e-2, 1e-9)
#: λ table of F₅/₂: 0 … LAM_MAX in steps LAM_STEP (linear interpolation of log F: error ≈ h²/8·|(log F)''|)
LAM_MAX, LAM_STEP = 12.0, 2.5e-4


@dataclass(frozen=True)
class CamTable:
    """One cam kind per cam sample (n,): valve lift [m], lift'' [m/rad²], cos φ, R [m], |sliding|,
    entrainment [m/rad], open weight; valve area [m²], port pressure [Pa], valves per engine."""

    lift: np.ndarray
    d2lift: np.ndarray
    cos_phi: np.ndarray
    radius: np.ndarray
    sliding: np.ndarray
    entrainment: np.ndarray
    weight: np.ndarray
    area: float
    port: float
    valves: int


@dataclass(frozen=True)
class EngineTables:
    spec: object
    theta: np.ndarray            #: (n, z) crank angle from each cylinder's firing TDC [rad]
    own: np.ndarray              #: (n, z) sample index of cylinder k's own angle in the engine frame
    bearings: dict               #: 'rod', 'main' → (D, L, c) [m]
    cams: dict                   #: 'intake', 'exhaust' → CamTable
    f52: tuple                   #: (λ grid, log F₅/₂(λ)) of `greenwood_tripp`


def engine_tables(spec, grid) -> EngineTables:
    """Point-independent data of ``spec`` on ``grid`` (computed once, outside the timing)."""
    g, vt, pk, br = spec.geometry, spec.valvetrain, spec.piston, spec.bearings
    options = {"offset": (getattr(g, "offset", 0.0), 0.0), "follower": (vt.follower, "flat_tappet"),
               "layout": (vt.layout, "direct"), "power_speed": (vt.power_speed, "sliding"),
               "shear_model": (vt.shear_model, "limiting"), "asperity_functions": (vt.asperity_functions, "exact"),
               "asperity_modulus": (vt.asperity_modulus, "E_star"), "tappet_rotation": (vt.tappet_rotation, 0.0),
               "base_circle_preload": (vt.base_circle_preload, 0.0), "friction_law": (br.friction_law, "eqs18_19"),
               "gas_force_reference": (pk.gas_force_reference, "below"),
               "coolant mode": (spec.coolant_pump.mode, "mechanical"), "fuel mode": (spec.fuel_pump.mode,
                                                                                   "volume_control")}
    other = {k: v for k, (v, want) in options.items() if v != want}
    if other:
        raise ValueError(f"plain baseline written for the reference engine's options only; this engine has {other}")
    n, tdc = grid.n_samples, grid.firing_angles(g.firing_order)
    theta = grid.alpha[:, None] - tdc[None, :]
    step = grid.period / n
    shifts = np.rint(tdc / step).astype(int)         # cylinder k fires shifts[k] samples after cylinder 1
    own = (np.arange(n)[:, None] + shifts[None, :]) % n
    geo = br.resolved(g.bore, g.cylinders)
    bearings = {k: (j.diameter, j.length, j.clearance) for k, j in (("rod", geo.rod), ("main", geo.main))}
    beta = grid.cam_ratio * grid.alpha
    cams = {}
    for kind in ("intake", "exhaust"):
        c = contact_geometry(vt, kind, beta)
        r = vt.rocker_ratio
        cams[kind] = CamTable(r * c.lift, r * c.d2lift, c.cos_phi, c.radius, np.abs(c.sliding), c.entrainment,
                              np.asarray(open_weight(r * c.lift, vt.open_lift)),
                              0.25 * math.pi * getattr(vt, f"{kind}_valve_diameter") ** 2,
                              getattr(vt, f"{kind}_port_pressure"), getattr(vt, f"n_{kind}_valves"))
    lam = np.arange(0.0, LAM_MAX + LAM_STEP / 2, LAM_STEP)
    return EngineTables(spec, theta, own, bearings, cams, (lam, np.log(greenwood_tripp(lam, 2.5))))


def _mechanism(t: EngineTables, w, p):
    """Zero-offset crank slider (Heywood 1988 §2.2): piston speed, side force, rod angular velocity, crank-pin
    and main loads, shapes (m, n, z) / (m, n, z + 1); ``w`` (m, 1, 1) [rad/s], ``p`` (m, n, z) [Pa]."""
    g, ms = t.spec.geometry, t.spec.masses
    r, lam = g.crank_radius, g.crank_radius / g.rod_length
    s, c = np.sin(t.theta), np.cos(t.theta)
    root = np.sqrt(1.0 - (lam * s) ** 2)
    v = r * w * (s + lam * s * c / root)
    a = r * w**2 * (c + lam * (c * c - s * s) / root + lam**3 * (s * c) ** 2 / root**3)
    piston = (p - P_MECH) * (0.25 * math.pi * g.bore**2) - ms.reciprocating * a
    side = piston * lam * s / root
    cen = ms.rotating * r * w**2
    px, py = -side - cen * s, -piston + cen * c
    pad = [(0, 0), (0, 0), (1, 1)]
    mx, my = (0.5 * (np.pad(f, pad)[..., 1:] + np.pad(f, pad)[..., :-1]) for f in (px, py))  # [T18] Fig. 6
    pin, main = np.sqrt(px**2 + py**2 + W_FORCE**2), np.sqrt(mx**2 + my**2 + W_FORCE**2)
    return v, side, lam * w * c / root, pin, main


def _piston(t: EngineTables, mu, v, side, p, p2, p3):
    """Ring pack + skirt friction power [W] per point [T18 Eqs 5–17]."""
    pk, bore = t.spec.piston, t.spec.geometry.bore
    st = pk.stribeck
    v_mag = np.sqrt(v**2 + W_SPEED**2) - W_SPEED
    pressures = {"top": (p, p2), "second": (p2, p3), "oil": (p3, t.spec.blowby.crankcase_pressure)}
    total = 0.0
    for name, ring in pk.rings.items():
        above, below = pressures[name]
        normal = ring.mounting_force + (0.0 if ring.back_pressure == "none" else math.pi * bore * ring.height * 0.5
                                        * ((above - below) + np.sqrt((above - below) ** 2 + W_PRESSURE**2)))
        S = mu * v_mag * math.pi * bore / normal                                  # Eq 9
        d = np.sqrt((S - st.S_cr) ** 2 + (st.transition_width * st.S_cr) ** 2)
        low, high = 0.5 * (S + st.S_cr - d), 0.5 * (S + st.S_cr + d)
        f = st.f0 + (st.f_cr - st.f0) * low / st.S_cr + st.B * high**st.m - st.f_cr   # Eqs 10–11
        total = total + f * normal
    skirt = pk.skirt_coefficient * np.sqrt(math.pi * bore * mu * np.sqrt(v**2 + W_SPEED**2)
                                           * np.sqrt(side**2 + W_FORCE**2))          # Eqs 12–16
    return np.sum(np.mean((total + skirt) * v_mag, axis=1), axis=-1)             # Eq 17


def ocvirk_eccentricity(W, tol: float = 1e-14, max_steps: int = 30):
    """ε of πε√(1 + Kε²)/(1 − ε²)² = W [T18 Eq. 21], K = 16/π² − 1, for all samples at once: Newton on the
    log of both sides in v = log u, u = −log(1 − ε²) (so ε² = 1 − e^{−u} ∈ (0, 1) for any v), from
    u₀ = ¼ log(1 + 4W²/π²), which has the right slopes for W → 0 (ε ≈ W/π) and W → ∞ (1 − ε² ≈ 2/√W)."""
    K, log_w = 16.0 / math.pi**2 - 1.0, np.log(W)
    v = np.log(0.25 * np.log1p(4.0 * W**2 / math.pi**2))
    for _ in range(max_steps):
        u = np.exp(v)
        e2 = -np.expm1(-u)
        g = math.log(math.pi) + 0.5 * np.log(e2) + 0.5 * np.log1p(K * e2) + 2.0 * u - log_w
        slope = u * (0.5 * (1.0 - e2) / e2 + 0.5 * K * (1.0 - e2) / (1.0 + K * e2) + 2.0)
        step = g / slope
        v = v - step
        if np.max(np.abs(step)) <= tol:
            return np.sqrt(-np.expm1(-np.exp(v)))
    raise RuntimeError(f"Ocvirk Newton not converged in {max_steps} steps (last step {np.max(np.abs(step)):.2g})")


def _bearings(t: EngineTables, mu, w, rod_rate, pin, main):
    """Rod + main bearing friction power [W] per point [T18 Eqs 18–23]."""
    rod_speed = w + rod_rate if t.spec.bearings.include_rod_rotation else w + 0.0 * rod_rate
    total = 0.0
    for load, speed, (D, L, c) in ((pin, rod_speed, t.bearings["rod"]), (main, w + 0.0 * main, t.bearings["main"])):
        W = 8.0 * load * c**2 / (mu * speed * D * L**3)
        eps = ocvirk_eccentricity(np.minimum(np.sqrt(W**2 + W_MIN**2), 1e12))
        s = np.sqrt(1.0 - eps**2)
        force = 0.25 * mu * D**2 * speed * L * 2.0 * math.pi / (c * s) \
            + c * load * math.pi * eps * s / np.sqrt(math.pi**2 * s**2 + 16.0 * eps**2) / D
        total = total + np.sum(np.mean(force * np.abs(speed) * D / 2.0, axis=1), axis=-1)
    return total


def greenwood_tripp(lam, n: float):
    """F_n(λ) = Γ(n+1)/√(2π)·e^{−λ²/4}·D_{−n−1}(λ) [T18 Eq. 35] (parabolic cylinder function D, A&S 19.5.3)."""
    return gamma(n + 1.0) / math.sqrt(2.0 * math.pi) * np.exp(-0.25 * lam**2) * pbdv(-(n + 1.0), lam)[0]


def _F2(lam):
    """F₂(λ) = ½(1 + λ²) erfc(λ/√2) − λ e^{−λ²/2}/√(2π) (the integral of Eq 35 done by parts)."""
    return 0.5 * (1.0 + lam**2) * erfc(lam / math.sqrt(2.0)) - lam * np.exp(-0.5 * lam**2) / math.sqrt(2.0 * math.pi)


def _F52(table: tuple[np.ndarray, np.ndarray], lam):
    """F₅/₂(λ) by linear interpolation of log F₅/₂ tabulated once (step `LAM_STEP`, error < 1e-8)."""
    grid, log_f = table
    if np.max(lam) > grid[-1]:
        raise ValueError(f"film parameter {np.max(lam):.3g} beyond the F5/2 table (0 to {grid[-1]:g})")
    return np.exp(np.interp(lam, grid, log_f))


def _valvetrain(t: EngineTables, mu, w, p):
    """Flat-tappet valve train friction power [W] per point [T18 Eqs 24–47, A.24–A.26]."""
    vt, z = t.spec.valvetrain, t.theta.shape[1]
    E, L, sigma = vt.effective_modulus, vt.cam_width, vt.roughness
    a_pv = t.spec.lubricant.get_oil().pressure_viscosity
    wc = 0.5 * w                                                      # cam speed [rad/s]
    p_own = p[:, t.own, np.arange(z)[None, :]]                        # cylinder k on its own angle
    total = 0.0
    for cam in t.cams.values():
        col = lambda x: x[:, None]  # noqa: E731 - (n,) cam table → (n, 1) against (m, n, z)
        raw = (cam.area * (p_own - cam.port) + vt.spring_preload + vt.spring_rate * col(cam.lift)
               + vt.moving_mass * col(cam.d2lift) * wc**2) / col(cam.cos_phi)          # Eqs A.24–A.26
        F = col(cam.weight) * raw
        F_law = 0.5 * (F + np.sqrt(F**2 + W_FORCE**2))
        x = np.clip(F / W_FORCE, 0.0, 1.0)
        gate = x**3 * (10.0 + x * (6.0 * x - 15.0))
        R, v_s = col(cam.radius), wc * col(cam.sliding)
        v_e = np.sqrt((wc * col(cam.entrainment)) ** 2 + vt.entrainment_floor**2)
        U, G, Wl = mu * v_e / (E * R), a_pv * E, F_law / (E * R * L)               # Eqs 25–27
        h0 = 2.65 * R * U**0.7 * G**0.54 * Wl**-0.13                               # Eq 24
        lam = h0 / sigma
        A = 2.0 * np.sqrt(8.0 * F_law * R / (math.pi * E * L)) * L                  # Eqs 33–34
        A_a = math.pi**2 * vt.rho_zeta_sigma**2 * A * _F2(lam)                 # Eq 31
        P_a = (16.0 * math.sqrt(2.0) / 15.0 * math.pi * vt.rho_zeta_sigma**2 * math.sqrt(vt.sigma_over_zeta)
               * 0.5 * E * A * _F52(t.f52, lam))                                       # Eq 32, E* = E'/2
        P_a = P_a / (1.0 + (P_a / F_law) ** 8) ** 0.125
        p_c = (F_law - P_a) / (A - A_a)                                             # Eq 41
        tau_n = mu * np.exp(a_pv * p_c) * v_s / h0                                  # Eqs 39, 42
        tau_l = vt.eyring_stress + vt.limiting_shear_slope * p_c                    # Eq 40
        tau = 0.5 * (tau_n + tau_l - np.sqrt((tau_n - tau_l) ** 2 + W_PRESSURE**2))
        friction = gate * (vt.eyring_stress * A_a + vt.boundary_coefficient * P_a + tau * (A - A_a))  # Eqs 29–30
        total = total + cam.valves * np.sum(np.mean(friction * v_s, axis=1), axis=-1)
    return total / z                                                                 # Eq 47


def raw_powers(t: EngineTables, speed, T_oil, p_rail, fuel, p_cyl, p_v2, p_v3) -> np.ndarray:
    """(6, m) raw powers [W]: piston, bearings, valve train, coolant, oil and fuel pump. ``speed`` [rad/s],
    ``T_oil`` [K], ``p_rail`` [Pa], ``fuel`` [kg/s] (m,); traces (m, n, z) [Pa]."""
    spec = t.spec
    w = np.asarray(speed, float)[:, None, None]
    mu = spec.lubricant.get_oil().viscosity(np.asarray(T_oil, float))[:, None, None]
    v, side, rod_rate, pin, main = _mechanism(t, w, p_cyl)
    n_rev = np.asarray(speed, float)
    cp, op, fp = spec.coolant_pump, spec.oil_pump, spec.fuel_pump
    coolant = cp.k1 * (cp.k2 * n_rev) ** 3 / cp.efficiency                                  # Eq 51
    mu_p, q = mu[:, 0, 0], op.k1 * n_rev                                                     # Eq 53
    dp = np.minimum(1e5 * (op.k2 * mu_p) ** op.k3 * (q * 6e4) ** (2.0 - op.k3), op.relief_pressure)  # Eqs 57–58
    oil = dp * q / op.efficiency                                                             # Eqs 52, 59
    flow = fp.k1 * (np.asarray(fuel, float) / fp.mass_flow_scale) ** fp.k2                   # Eq 63
    fuel_pump = flow * np.asarray(p_rail, float) / fp.efficiency                              # Eq 60
    return np.stack([_piston(t, mu, v, side, p_cyl, p_v2, p_v3), _bearings(t, mu, w, rod_rate, pin, main),
                     _valvetrain(t, mu, w, p_cyl), coolant, oil, fuel_pump])
