"""Virtual test bench: synthetic steady-state bench data of an engine in the `bench` layout.

Two sources of the "true" mechanical losses N_fr + N_a of each operating point:

- mode ``a`` (`model_truth`): this package's model with known factors of [T18 Eq. 65] (`TRUE_FACTORS`)
  plus a small effect the model does not contain: a crankshaft-seal friction torque ∝ speed,
  N_seal = c_s·ω² (`SEAL_TORQUE_PER_SPEED`) — for recovery tests of the calibration;
- mode ``b`` (`correlation_truth`): the friction of the independent Patton–Nitschke–Heywood correlations
  with the Sandoval–Heywood viscosity scaling (`baselines.pnh_fmep`: crankshaft + reciprocating + valve
  train) plus this model's auxiliaries (coolant, oil, fuel pumps) — to test whether the physics follows an
  engine it did not generate. Its component split maps the PNH terms onto this model's components
  (`PNH_COMPONENTS`: piston = skirt + ring tension + ring gas loading, bearings = main and rod bearings,
  valve train = cam bearings and seals, followers, valve oscillation); the crankshaft seals have no model
  component and stay in the total only.

The "engine" runs on the synthetic cylinder pressure of `engine.pressure` (true traces); its brake torque is
M_e = (N_i,net − N_fr − N_a)/ω ([T18 Eq. 1]). `measure` then draws the bench readings: Gaussian errors with
the 1-sigma accuracies of [T18 Table 2] as `bench.CHANNELS` states them (speed 2 rpm, torque 0.5 N·m, fuel
0.2 %, temperatures 1.5 K, ...), a pressure-transducer gain error per point (0.3 %, the same for all
cylinders, as `bench.BenchData.experimental_loss_sigma` assumes), a pegging offset per point and cylinder,
white noise per sample and the 0.01 bar resolution of the written files.

The true engine is any engine spec with chosen true values (`parameters.edited_spec`: TOML key paths in the
keys' units, validated by the schema). The command ``mechloss virtual-bench --engine E [--set KEY=VALUE ...]
[--truth model|pnh] [--noise none|table2] [--components] [--seed N] --out DIR`` (`run.write_virtual_bench`)
writes a data set and records the true engine (``engine_true.toml``), the values set and the seed in
metadata.toml. The shipped data sets (``mechloss_casadi/data/bench/<name>/``, README there) are recreated by::

    mechloss virtual-bench --set calibration.k1_pis=0.8 --set calibration.k2_pis_per_rpm=1e-4 \
        --set calibration.k_bear=1.3 --set calibration.k_valv=0.9 --seal-torque-Nms 5e-4 \
        --out mechloss_casadi/data/bench/virtual_model_a
    mechloss virtual-bench --truth pnh --out mechloss_casadi/data/bench/virtual_pnh_b
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .baselines import BaselineEngine, fmep_to_power, pnh_fmep
from .bench import BenchData, parse_uncertainty, write_bench
from .engine.factors import CalibrationFactors
from .engine.pressure import boost_for_load
from .engine.spec import EngineSpec, spec_to_toml
from .errors import DataError
from .model import COMPONENTS, EngineLossModel, active_components
from .points import reference_map
from .units import to_si

#: "true" constants of mode a (the example of the issue): k_pis = 0.8 + 1e-4·n[rpm], k_bear 1.3, k_valv 0.9
TRUE_FACTORS = CalibrationFactors.from_table(
    {"k1_pis": 0.8, "k2_pis_per_rpm": 1e-4, "k_bear": 1.3, "k_valv": 0.9,
     "source": "virtual bench mode a: known true constants (assumption for recovery tests)"})
#: unmodelled seal friction torque per crank speed [N·m·s/rad]: 0.2 N·m (88 W) at 4000 rpm, assumption of the
#: order of two radial lip seals (Heywood 1988 §13.5: seal FMEP ≈ 1 kPa order)
SEAL_TORQUE_PER_SPEED = 5e-4
#: units of the written points.csv
FILE_UNITS = {"speed": "rpm", "torque": "Nm", "fuel": "g_per_s", "T_oil": "degC", "T_coolant": "degC",
              "p_rail": "bar", "p_oil": "bar", "coolant_flow": "lpm", "load": "pct",
              **{f"{prefix}N_{c}": "W" for c in COMPONENTS for prefix in ("", "sigma_")}}


#: smallest stated 1-sigma of a component power [W] (a component near 0 W is still measured to 1 mW)
COMPONENT_SIGMA_FLOOR = 1e-3


@dataclass(frozen=True)
class Noise:
    """1-sigma measurement errors of the virtual bench (defaults: [T18] Table 2 via `bench.CHANNELS`).

    Relative values are fractions; pressure_gain is per point (all cylinders), pegging per point and
    cylinder (an offset: no effect on ∮p dV), white per sample; resolution rounds the traces (0 = off).
    """

    speed_rpm: float = 2.0
    torque_Nm: float = 0.5
    fuel_relative: float = 0.002
    temperature_K: float = 1.5
    p_rail_relative: float = 0.01
    p_oil_bar: float = 0.02
    coolant_flow_relative: float = 0.02
    pressure_gain_relative: float = 0.003
    pegging_bar: float = 0.05
    white_bar: float = 0.02
    resolution_bar: float = 0.01
    #: 1-sigma of a component power from a strip-down / motoring test, relative; assumption (2 %)
    component_relative: float = 0.02

    def __post_init__(self):
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not (np.isfinite(value) and value >= 0):
                raise DataError(f"Noise.{f.name} = {value!r}: must be a finite number >= 0")

    @classmethod
    def off(cls) -> Noise:
        """No measurement error at all (noise-free recovery)."""
        return cls(**{f.name: 0.0 for f in dataclasses.fields(cls)})

    def component_sigma(self, power) -> np.ndarray:
        """Stated 1-sigma [W] of measured component powers ``power`` [W]: `component_relative` of the value,
        at least `COMPONENT_SIGMA_FLOOR`."""
        return np.maximum(self.component_relative * np.abs(np.asarray(power, float)), COMPONENT_SIGMA_FLOOR)

    def uncertainty_table(self) -> dict[str, float]:
        """The ``[uncertainty]`` table (1-sigma, units in the keys) that describes this noise."""
        return {"speed_rpm": self.speed_rpm, "torque_Nm": self.torque_Nm, "fuel_pct": 100 * self.fuel_relative,
                "T_oil_K": self.temperature_K, "T_coolant_K": self.temperature_K,
                "p_rail_pct": 100 * self.p_rail_relative, "p_oil_bar": self.p_oil_bar,
                "coolant_flow_pct": 100 * self.coolant_flow_relative,
                "p_cyl_pct": 100 * self.pressure_gain_relative}


@dataclass(frozen=True)
class Truth:
    """The true state of the virtual engine at each point (SI).

    points: model points table (point_id, speed, load, fuel, T_oil, T_coolant, p_rail, coolant_flow);
    traces: p_cyl, p_v2, p_v3 (points, n, z) [Pa]; raw (points, 6) model component powers at factors 1 [W];
    loss: true N_fr + N_a [W]; indicated: true N_i,net [W]; oil_dp [Pa]; coolant_flow [m³/s];
    source: how the losses were made (written to metadata.toml); components: true power of each component
    (points, len(COMPONENTS)) [W] in `COMPONENTS` order, None when the source has no such split.
    """

    mode: str
    points: pd.DataFrame
    traces: Mapping[str, np.ndarray]
    raw: np.ndarray
    loss: np.ndarray
    indicated: np.ndarray
    oil_dp: np.ndarray
    coolant_flow: np.ndarray
    source: Mapping[str, object]
    components: np.ndarray | None = None

    @property
    def torque(self) -> np.ndarray:
        """True brake torque M_e = (N_i,net − N_fr − N_a)/ω [N·m] ([T18 Eq. 1])."""
        return (self.indicated - self.loss) / self.points["speed"].to_numpy(float)


def _evaluate(model: EngineLossModel, points: pd.DataFrame | None, interring: Mapping | None,
              factors=None) -> tuple[pd.DataFrame, dict, pd.DataFrame, np.ndarray]:
    points = reference_map(model.spec) if points is None else points.reset_index(drop=True)
    traces = model.complete_traces(points, {**model.traces(points), **dict(interring or {})})
    traces = {k: traces[k] for k in ("p_cyl", "p_v2", "p_v3")}
    table = model.evaluate(points, traces, factors)
    absent = model.spec.absent_inputs()
    bench = BenchData(points.drop(columns=["coolant_flow", *absent]).assign(torque=0.0), traces["p_cyl"],
                      model.spec.geometry, model.grid, absent=absent)
    return points, traces, table, bench.indicated_power()


def _truth(mode, model, points, traces, table, indicated, loss, source, split: bool) -> Truth:
    raw = table[[f"{c}_raw" for c in COMPONENTS]].to_numpy(float)
    return Truth(mode, points, traces, raw, np.asarray(loss, float), indicated,
                 table["oil_dp"].to_numpy(float), table["coolant_flow_used"].to_numpy(float), source,
                 table[list(COMPONENTS)].to_numpy(float) if split else None)


def model_truth(model: EngineLossModel, points: pd.DataFrame | None = None,
                factors: CalibrationFactors = TRUE_FACTORS, seal_torque_per_speed: float = SEAL_TORQUE_PER_SPEED,
                interring: Mapping[str, np.ndarray] | None = None) -> Truth:
    """Mode a: N_fr + N_a = the model with ``factors`` ([T18 Eq. 65]) + c_s·ω² (unmodelled seal friction).

    points: SI model points (default: the engine map); interring: optional p_v2/p_v3 (points, n, z) [Pa]
    instead of the blow-by labyrinth.
    """
    if not seal_torque_per_speed >= 0:
        raise DataError(f"seal_torque_per_speed = {seal_torque_per_speed}: must be >= 0 N·m·s/rad")
    points, traces, table, indicated = _evaluate(model, points, interring, factors.vector())
    omega = points["speed"].to_numpy(float)
    loss = table["N_total"].to_numpy(float) + seal_torque_per_speed * omega**2
    seal = " + unmodelled seal friction" if seal_torque_per_speed > 0 else " (no unmodelled effect)"
    source = {"mode": f"a: own model with known constants{seal}",
              **{f"true_{k}": v for k, v in factors.to_table().items() if k != "source"},
              "seal_torque_per_speed_Nms": seal_torque_per_speed}
    return _truth("a", model, points, traces, table, indicated, loss, source, split=True)


#: PNH terms (`baselines.pnh_fmep`) that make up each friction component of this model; the crankshaft seals
#: (``crankshaft_seals``) are in no component
PNH_COMPONENTS: dict[str, tuple[str, ...]] = {
    "piston": ("piston_skirt", "ring_tension", "ring_gas_loading"),
    "bearings": ("main_bearings", "main_bearing_turbulence", "rod_bearings"),
    "valvetrain": ("cam_bearings", "cam_seals", "follower", "valve_oscillating_hydrodynamic",
                   "valve_oscillating_mixed"),
}


def correlation_truth(model: EngineLossModel, points: pd.DataFrame | None = None,
                      engine: BaselineEngine | None = None, interring: Mapping[str, np.ndarray] | None = None
                      ) -> Truth:
    """Mode b: N_fr from the PNH/Sandoval–Heywood correlations (`baselines.pnh_fmep`, boost from
    `engine.pressure.boost_for_load`, viscosity of the engine's oil at T_oil) + the model's auxiliaries
    (coolant, oil and fuel pumps with the spec's factors)."""
    engine = engine or BaselineEngine.from_table({})
    points, traces, table, indicated = _evaluate(model, points, interring)
    omega = points["speed"].to_numpy(float)
    boost = boost_for_load(model.spec.full_load, omega, np.clip(points["load"].to_numpy(float), 0.0, 1.0))
    mu = model.spec.lubricant.get_oil().viscosity(points["T_oil"].to_numpy(float))
    form = "sandoval"
    pnh = pnh_fmep(engine, omega, p_intake=boost, viscosity=mu, form=form)
    friction = sum(pnh.power[g] for g in ("crankshaft", "reciprocating", "valvetrain"))
    auxiliaries = table[list(COMPONENTS[3:])].to_numpy(float).sum(axis=1)
    source = {"mode": "b: PNH (SAE 890836) + Sandoval-Heywood (SAE 2003-01-0725) friction, model auxiliaries",
              "baseline_follower": engine.follower, "baseline_layout": engine.layout, "baseline_form": form,
              "baseline_coefficients": "per-layout table of mechloss_casadi.baselines, each value with its "
                                       "source (docs/errata.md #N22)"}
    truth = _truth("b", model, points, traces, table, indicated, friction + auxiliaries, source, split=True)
    components = truth.components.copy()
    for c, terms in PNH_COMPONENTS.items():
        components[:, COMPONENTS.index(c)] = fmep_to_power(sum(pnh.terms[t] for t in terms), engine.displacement,
                                                           omega)
    return dataclasses.replace(truth, components=components)


def measure(truth: Truth, model: EngineLossModel, noise: Noise | None = None, seed: int = 0,
            components: bool = False, stated: Noise | None = None) -> BenchData:
    """Bench readings of ``truth`` with measurement errors drawn from ``noise`` (default [T18 Table 2]) →
    `BenchData`; ``components``: also each component's power ``N_<component>`` [W] with its 1-sigma
    ``sigma_N_<component>`` (`Noise.component_relative` of the true value, at least 1 mW), as a strip-down
    test gives them. ``stated``: the 1-sigma the data set states ([uncertainty], sigma columns; default
    ``noise``), e.g. Table 2 for exact readings (``noise=Noise.off()``) that a fit can still weigh."""
    noise = noise or Noise()
    stated = stated or noise
    rng = np.random.default_rng(seed)
    pts = truth.points
    m = len(pts)

    def normal(scale, shape=(m,)):
        return rng.normal(0.0, 1.0, shape) * scale

    speed = pts["speed"].to_numpy(float)
    table = pd.DataFrame({
        "point_id": pts["point_id"].astype(str),
        "speed": speed + normal(to_si(noise.speed_rpm, "rpm")),
        "torque": truth.torque + normal(noise.torque_Nm),
        "fuel": pts["fuel"].to_numpy(float) * (1 + normal(noise.fuel_relative)),
        "T_oil": pts["T_oil"].to_numpy(float) + normal(noise.temperature_K),
        "T_coolant": pts["T_coolant"].to_numpy(float) + normal(noise.temperature_K),
        "p_rail": pts["p_rail"].to_numpy(float) * (1 + normal(noise.p_rail_relative)),
        "p_oil": truth.oil_dp + normal(to_si(noise.p_oil_bar, "bar")),
        "coolant_flow": truth.coolant_flow * (1 + normal(noise.coolant_flow_relative)),
        "load": pts["load"].to_numpy(float),
    })
    absent = model.spec.absent_inputs()     # no coolant temperature of an air-cooled engine, ...
    table = table.drop(columns=list(absent))
    if components:
        if truth.components is None:
            raise DataError(f"virtual bench mode {truth.mode}: the source has no component split; use mode a")
        present = active_components(model.spec)   # an absent auxiliary has no channel on a bench
        for i, c in enumerate(COMPONENTS):
            if c not in present:
                continue
            true = truth.components[:, i]
            table[f"N_{c}"] = true * (1 + normal(noise.component_relative))
            table[f"sigma_N_{c}"] = stated.component_sigma(true)
    p = np.asarray(truth.traces["p_cyl"], float)
    _, _n, z = p.shape
    measured = (p * (1 + normal(noise.pressure_gain_relative))[:, None, None]
                + normal(to_si(noise.pegging_bar, "bar"), (m, 1, z)) + normal(to_si(noise.white_bar, "bar"), p.shape))
    if noise.resolution_bar > 0:
        step = float(to_si(noise.resolution_bar, "bar"))
        measured = np.round(measured / step) * step
    if np.any(measured <= 0):
        raise DataError("measure: the noise made a cylinder pressure <= 0; reduce pegging/white noise")
    return BenchData(table, measured, model.spec.geometry, model.grid,
                     parse_uncertainty(stated.uncertainty_table()), FILE_UNITS, absent)


def write_dataset(path: str | Path, truth: Truth, bench: BenchData, *, command: str, seed: int,
                  noise: Noise, spec: EngineSpec | None = None, settings: Mapping[str, object] | None = None
                  ) -> list[Path]:
    """Write ``bench`` in the bench layout with metadata.toml ([source]: synthetic, how made, seed, the values
    ``settings`` set on the engine) and README.md; with ``spec`` (the true engine) also ``engine_true.toml``."""
    source = {"synthetic": True, "generator": "mechloss_casadi.virtual_bench", "command": command, "seed": seed,
              "n_samples": bench.grid.n_samples, **dict(truth.source),
              **{f"noise_{f.name}": getattr(noise, f.name) for f in dataclasses.fields(noise)},
              **({"set": [f"{k}={v}" for k, v in settings.items()]} if settings else {})}
    name = spec.name if spec is not None else "tormos2018"
    description = spec.description if spec is not None else "reference engine of mechloss_casadi (DV6-type 1.6 l)"
    if spec is not None:
        source["true_engine"] = TRUE_ENGINE_FILE
    files = write_bench(path, bench, units=FILE_UNITS, metadata={
        "engine": {"name": name, "description": description}, "source": source})
    if spec is not None:
        (Path(path) / TRUE_ENGINE_FILE).write_text(spec_to_toml(spec), encoding="utf-8")
        files.append(Path(path) / TRUE_ENGINE_FILE)
    errors = ("Readings carry Gaussian errors with the 1-sigma accuracies of Tormos et al. 2018, Table 2"
              if any(getattr(noise, f.name) for f in dataclasses.fields(noise)) else
              "Readings are exact (no noise drawn); metadata.toml [uncertainty] states the 1-sigma of the\n"
              "instruments (Tormos et al. 2018, Table 2), which a fit uses as weights")
    readme = Path(path) / "README.md"
    readme.write_text(
        f"# Synthetic bench data (virtual test bench, mode {truth.mode})\n\n"
        f"NOT MEASURED DATA. Generated by `mechloss_casadi.virtual_bench` for the engine `{name}`"
        f"{f' ({TRUE_ENGINE_FILE})' if spec is not None else ''}:\n{truth.source['mode']}.\n\n"
        f"{errors} (see\nmetadata.toml [uncertainty] and [source]); traces are one cycle per cylinder at 0.01 bar "
        f"resolution.\n\nRecreate with:\n\n    {command}\n", encoding="utf-8")
    return [*files, readme]


#: file of a written data set that holds the true engine (the spec with the values set)
TRUE_ENGINE_FILE = "engine_true.toml"
#: source of the true losses by ``--truth``: this model (mode a) or the PNH correlation (mode b)
TRUTHS = {"model": model_truth, "pnh": correlation_truth}
#: noise by ``--noise``: none (exact readings, Table 2 stated) or the [T18 Table 2] accuracies
NOISES = ("none", "table2")
