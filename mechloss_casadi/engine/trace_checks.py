"""Plausibility of a cylinder-pressure trace: warnings that name the trace and the likely cause.

Checks (absolute pressure p [Pa] on α_k = k·720/n °CA from the cylinder's own firing TDC):

1. **Intake level**: the mean over intake BDC (540 ± 5 °CA) lies in 0.3–6 bar absolute (from throttled
   SI to high boost; assumption), and within ±40 % of the intake pressure when it is known. Near 0 means a
   relative (gauge) signal that was not pegged; far above means an offset or a unit slip.
2. **Peak pressure vs compression**: a motored cylinder reaches p_bdc·ε^n (ε the compression ratio,
   n = 1.33, Heywood 1988 §9.2, with p_bdc the intake level); combustion raises the peak by a factor of up to
   about 3–4 (diesel full load ~1.7, SI up to ~4: Heywood 1988 Figs. 9-2, 10-4). A ratio outside 0.6–5 is
   reported with the power of ten it is away (bar read as kPa, MPa as bar, ...); above 300 bar is beyond any
   production engine (assumption: heavy-duty diesels reach 220–250 bar).
3. **Compression exponent**: the slope of log p – log V on −60…−30 °CA (valves closed, before injection)
   lies in 1.28–1.40 (Heywood 1988 §9.2: 1.3 ± 0.05 for diesel compression; ensemble-averaged motored
   diesel traces show 1.32–1.38). A TDC error δ moves it by about 0.02 per °CA (true TDC earlier than
   assumed → larger exponent), so the band flags a TDC error of 1 °CA only when the true exponent lies near
   a band edge and of 2–4 °CA in general; the TDC itself comes from a motoring trace (`engine.tdc`). A wrong
   compression ratio or leakage also move the exponent.
4. **log p – log V shape**: compression from −100 to −30 °CA is a straight line in log p – log V (a
   polytrope) to within 5 % in p; larger deviations mean noise, a wrong angle scale or valve events.
"""

from __future__ import annotations

import math

import numpy as np

from ..channels import P_CYL
from .kinematics import Geometry, cylinder_volume

INTAKE_RANGE_PA: tuple[float, float] = (0.3e5, 6.0e5)
PEAK_RATIO_RANGE: tuple[float, float] = (0.6, 5.0)
P_MAX_LIMIT_PA = P_CYL.high        # the cylinder-pressure channel's physical range (`channels.P_CYL`)
EXPONENT_RANGE: tuple[float, float] = (1.28, 1.40)
EXPONENT_WINDOW_DEG: tuple[float, float] = (-60.0, -30.0)
SHAPE_WINDOW_DEG: tuple[float, float] = (-100.0, -30.0)
SHAPE_TOLERANCE = 0.05
MOTORED_EXPONENT = 1.33


def compression_exponent(geometry: Geometry, p, window_deg: tuple[float, float] = EXPONENT_WINDOW_DEG) -> float:
    """Polytropic exponent n = −d ln p / d ln V [-]: least-squares slope over ``window_deg`` (°CA, φ < 0)."""
    p = np.asarray(p, dtype=float)
    alpha_deg = np.arange(p.size) * 720.0 / p.size
    phi = np.mod(alpha_deg + 360.0, 720.0) - 360.0
    sel = (phi >= window_deg[0]) & (phi <= window_deg[1])
    ln_v = np.log(np.asarray(cylinder_volume(geometry, np.radians(alpha_deg[sel])), dtype=float))
    return float(-np.polyfit(ln_v, np.log(p[sel]), 1)[0])


def _unit_hint(ratio: float) -> str:
    power = round(math.log10(ratio))
    hints = {1: "a factor 10: MPa data read as bar ×10? or bar as MPa", 2: "a factor 100: kPa data labelled bar",
             3: "a factor 1000: mbar or hPa data labelled bar", 5: "a factor 1e5: Pa data labelled bar",
             -1: "a factor 1/10: MPa data labelled bar", -2: "a factor 1/100: bar data labelled kPa",
             -5: "a factor 1e-5: bar data labelled Pa"}
    return hints.get(power, f"about 10^{power} away") if power else "no unit slip (a factor ~1)"


def unit_slip(geometry: Geometry, p, intake_pressure: float | None = None) -> str | None:
    """The probable unit slip of trace ``p`` [Pa] when its peak is outside the plausible multiple of what
    compression allows by a power of ten (check 2 of the module docstring) or above `P_MAX_LIMIT_PA`; None
    when the peak is plausible."""
    p = np.asarray(p, dtype=float)
    bdc = np.abs(np.arange(p.size) * 720.0 / p.size - 540.0) <= max(5.0, 360.0 / p.size)
    level = float(np.mean(p[bdc]))
    if (np.max(p) > P_MAX_LIMIT_PA or not INTAKE_RANGE_PA[0] <= level <= INTAKE_RANGE_PA[1]) and level > 0:
        power = round(math.log10(level / 1e5))       # the whole trace scaled: intake level ~1 bar apart by 10^k
        if power != 0:
            return _unit_hint(10.0**power)
    reference = max(intake_pressure if intake_pressure is not None else level, 0.3e5)
    ratio = float(np.max(p)) / (reference * geometry.compression_ratio ** MOTORED_EXPONENT)
    if not PEAK_RATIO_RANGE[0] <= ratio <= PEAK_RATIO_RANGE[1] and round(math.log10(ratio)) != 0:
        return _unit_hint(ratio)
    return "a unit slip (peak above any production engine)" if np.max(p) > P_MAX_LIMIT_PA else None


def check_trace(geometry: Geometry, p, name: str, intake_pressure: float | None = None) -> list[str]:
    """Plausibility warnings (module docstring) of one own-frame trace ``p`` [Pa] called ``name``."""
    p = np.asarray(p, dtype=float)
    n = p.size
    alpha_deg = np.arange(n) * 720.0 / n
    notes = []
    bdc = np.abs(alpha_deg - 540.0) <= max(5.0, 360.0 / n)
    p_bdc = float(np.mean(p[bdc]))
    p_max = float(np.max(p))
    if not INTAKE_RANGE_PA[0] <= p_bdc <= INTAKE_RANGE_PA[1]:
        cause = ("a relative (gauge) signal not pegged: peg it (pegging 'intake' with p_boost, or 'polytropic')"
                 if p_bdc < INTAKE_RANGE_PA[0] else "a pressure offset or a unit slip")
        notes.append(f"{name}: intake-BDC pressure {p_bdc / 1e5:.3g} bar outside "
                     f"{INTAKE_RANGE_PA[0] / 1e5:g}-{INTAKE_RANGE_PA[1] / 1e5:g} bar absolute; likely {cause}")
    elif intake_pressure is not None and abs(p_bdc / intake_pressure - 1.0) > 0.4:
        notes.append(f"{name}: intake-BDC pressure {p_bdc / 1e5:.3g} bar vs intake pressure "
                     f"{intake_pressure / 1e5:.3g} bar; likely a pegging offset or a relative/absolute slip")
    reference = max(intake_pressure if intake_pressure is not None else p_bdc, 0.3e5)
    motored = reference * geometry.compression_ratio ** MOTORED_EXPONENT
    ratio = p_max / motored
    if not PEAK_RATIO_RANGE[0] <= ratio <= PEAK_RATIO_RANGE[1]:
        notes.append(f"{name}: peak {p_max / 1e5:.4g} bar is {ratio:.3g} × the motored peak "
                     f"{motored / 1e5:.3g} bar that compression ratio {geometry.compression_ratio:g} and "
                     f"{reference / 1e5:.3g} bar at BDC allow (plausible {PEAK_RATIO_RANGE[0]:g}-"
                     f"{PEAK_RATIO_RANGE[1]:g}); likely {_unit_hint(ratio)}, or a wrong compression ratio")
    if p_max > P_MAX_LIMIT_PA:
        notes.append(f"{name}: peak {p_max / 1e5:.4g} bar above {P_MAX_LIMIT_PA / 1e5:g} bar; likely a unit slip")
    exponent = compression_exponent(geometry, p)
    if not EXPONENT_RANGE[0] <= exponent <= EXPONENT_RANGE[1]:
        side = "earlier" if exponent > EXPONENT_RANGE[1] else "later"
        notes.append(f"{name}: compression exponent {exponent:.3f} on {EXPONENT_WINDOW_DEG[0]:g}…"
                     f"{EXPONENT_WINDOW_DEG[1]:g} degCA outside {EXPONENT_RANGE[0]:g}-{EXPONENT_RANGE[1]:g}; "
                     f"likely a TDC error (true TDC {side} than assumed, ~0.02 per degCA; run `mechloss tdc` "
                     f"on a motoring trace), a wrong compression ratio or a pressure offset")
    phi = np.mod(alpha_deg + 360.0, 720.0) - 360.0
    sel = (phi >= SHAPE_WINDOW_DEG[0]) & (phi <= SHAPE_WINDOW_DEG[1])
    ln_v = np.log(np.asarray(cylinder_volume(geometry, np.radians(alpha_deg[sel])), dtype=float))
    ln_p = np.log(np.clip(p[sel], 1.0, None))
    deviation = float(np.max(np.abs(ln_p - np.polyval(np.polyfit(ln_v, ln_p, 1), ln_v))))
    if deviation > SHAPE_TOLERANCE:
        notes.append(f"{name}: compression {SHAPE_WINDOW_DEG[0]:g}…{SHAPE_WINDOW_DEG[1]:g} degCA deviates "
                     f"{100 * deviation:.1f} % from a straight log p - log V line; likely noise, a wrong angle "
                     f"scale or unit, a pressure offset, or valve events in the window")
    return notes
