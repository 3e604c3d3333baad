"""Re-calibrate the reference engine's Eq-65 constants on component-resolved data (issue 14 item 7).

The PNH/Sandoval-Heywood correlation (SAE 890836, 2003-01-0725) stands in for the engine: `mechloss
virtual-bench --truth pnh --components --noise none` writes its friction per model component (the PNH terms
mapped onto piston, bearings and valve train; the crankshaft seals have no model component) and the
model's pumps, on the 28-point map. The four constants k1_pis, k2_pis, k_bear, k_valv are then fitted

- to the component channels (what the [calibration] block of tormos2018.toml holds), and
- to the total N_fr + N_a alone, to show what total-loss data do with the split (the identifiability
  report: the same total, a different split).

The same from the command line:

    mechloss virtual-bench --truth pnh --components --noise none --out pnh_components
    mechloss calibrate pnh_components --channels components --no-profile --out fit_components \\
        --free calibration.k1_pis,calibration.k2_pis_per_rpm,calibration.k_bear,calibration.k_valv

About 1-2 minutes at 720 samples (the blow-by labyrinth of the model takes most of it).

Run: python examples/recalibrate_reference_engine.py [--samples 720] [--out recalibration]
"""

import argparse
from pathlib import Path

import mechloss_casadi as ml
from mechloss_casadi.identification import run_parameter_calibration
from mechloss_casadi.run import write_virtual_bench

FACTORS = ["calibration.k1_pis", "calibration.k2_pis_per_rpm", "calibration.k_bear", "calibration.k_valv"]

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--samples", type=int, default=720)
parser.add_argument("--out", default="recalibration")
args = parser.parse_args()

out = Path(args.out)
spec = ml.load_engine("tormos2018")
write_virtual_bench(spec, out / "pnh_components", truth="pnh", noise="none", components=True,
                    n_samples=args.samples, progress=print)
for channels in ("components", "total"):
    print(f"\n=== fit to the {channels} channel(s) ===")
    print(run_parameter_calibration(out / "pnh_components", spec, FACTORS, out / f"fit_{channels}",
                                    channels=channels, n_samples=args.samples, profile=False, progress=print))
print(f"\nthe engine fitted to the components: {out / 'fit_components' / 'engine_fitted.toml'}")
