"""Calibrate the Eq 65 constants of the reference engine on the shipped synthetic bench data set (b).

Data set (b) (mechloss_casadi/data/bench/virtual_pnh_b) is SYNTHETIC: its N_fr + N_a come from the
independent PNH/Sandoval–Heywood friction correlations plus this model's pumps, with [T18] Table 2 noise.
The script loads it, fits k1_pis, k2_pis, k_bear, k_valv in one Ipopt NLP, compares the three Hessian
options, prints the constants with 95 % intervals and writes a loadable engine TOML. On total-loss data the
four constants are not identifiable (the split between piston, bearings and valve train is not seen): the
reference engine's shipped constants come from component-resolved data instead
(examples/recalibrate_reference_engine.py; the comment of [calibration] in tormos2018.toml). About 2 minutes at 720
samples (the blow-by labyrinth of the model takes ≈1.5 s per point); ``--samples 180`` for a quick look.

Run: python examples/calibrate_reference_engine.py [--samples 720] [--out calibrated_engine.toml]
"""

import argparse
from importlib import resources

import mechloss_casadi as ml
from mechloss_casadi import calibration as cal
from mechloss_casadi.bench import load_bench
from mechloss_casadi.model import COMPONENTS, EngineLossModel, ModelOptions

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--samples", type=int, default=720)
parser.add_argument("--out", default="calibrated_engine.toml")
args = parser.parse_args()

spec = ml.load_engine("tormos2018")
model = EngineLossModel(spec, ModelOptions(n_samples=args.samples))
data = resources.files("mechloss_casadi").joinpath("data", "bench", "virtual_pnh_b")
bench, meta = load_bench(data, spec.geometry, model.grid)
print(f"{meta['n_points_kept']} points kept, dropped: {meta['dropped'] or 'none'}")

# the model's component powers do not depend on the constants: evaluate once, fit many times
traces = cal.model_traces(bench, model)                   # blow-by labyrinth: the slow part
raw = cal.model_components(bench, model, traces)[[f"{c}_raw" for c in COMPONENTS]].to_numpy()
sigma = (bench.experimental_loss_sigma() ** 2 + cal.input_sigma(bench, model, traces) ** 2) ** 0.5
fits = {}
for hessian in cal.HESSIANS:
    fits[hessian] = fit = cal.fit_factors(raw, bench.omega, bench.experimental_loss_power(), sigma,
                                          point_ids=bench.point_ids, base=spec.calibration,
                                          options=cal.CalibrationOptions(hessian=hessian))
    print(f"{hessian:>15}: {fit.iterations:3d} Ipopt iterations, {1e3 * fit.wall_time:6.1f} ms, "
          f"R² = {fit.r_squared:.4f}, RMSE = {fit.rmse:.0f} W")
result = fits["gauss-newton"]

print(result.table()[["name", "toml_key", "value_toml", "ci95_low_toml", "ci95_high_toml"]].to_string(index=False))
print("correlation:\n", result.correlation.round(3))
relative = cal.fit_factors(raw, bench.omega, bench.experimental_loss_power(), sigma, base=spec.calibration,
                           options=cal.CalibrationOptions(weighting="relative"))
print("relative-error weighting (docs/design.md §5):",
      {n: round(float(v), 6) for n, v in zip(relative.names, relative.values, strict=True)})
with open(args.out, "w", encoding="utf-8") as f:
    f.write(result.to_toml(spec, "examples/calibrate_reference_engine.py on data set (b)"))
print(f"wrote {args.out}; load it with mechloss_casadi.load_engine({args.out!r})")
