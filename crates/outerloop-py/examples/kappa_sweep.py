"""κ̂ (the sensor gain the law assumes, eq. 13) swept on the Fig. 5 cell for eq. 6 and the
recommended law, beside the certificate's stable range; plotted with matplotlib.

    python kappa_sweep.py [--out kappa_sweep.png] [--no-plot]
"""
import argparse

import numpy as np

import outerloop

p = argparse.ArgumentParser()
p.add_argument("--out", default="kappa_sweep.png")
p.add_argument("--no-plot", action="store_true")
args = p.parse_args()

scenario = outerloop.default_scenario()
names = [law["name"] for law in scenario["law"]]
kappas = np.round(np.arange(0.5, 3.01, 0.25), 2)
curves = {}
for law in ["eq6", "adaptive+ff"]:
    i = names.index(law)
    points = outerloop.sweep(scenario, f"law.{i}.kappa", kappas, laws=[law])  # in parallel
    curves[law] = [(k, r[law].rms_error_m, r[law].verdict) for k, r in points]
    limit = outerloop.certify(dict(scenario, law=[scenario["law"][i]]))[law]
    print(f"{law}: certified κ̂ range {limit['kappa_min']} … {limit['kappa_max']} ({'stable' if limit['stable'] else 'not certified'})")
    for k, rms, verdict in curves[law]:
        print(f"  κ̂ = {k:4.2f}: RMS {rms * 1e3:8.3f} mm  {verdict}")

if not args.no_plot:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for law, pts in curves.items():
        k = [x[0] for x in pts]
        rms = [x[1] * 1e3 if x[2] == "stable" else np.nan for x in pts]
        ax.plot(k, rms, "o-", label=law)
        bad = [x[0] for x in pts if x[2] != "stable"]
        if bad:
            ax.plot(bad, [ax.get_ylim()[1] * 0.95] * len(bad), "x", color=ax.lines[-1].get_color(),
                    label=f"{law}: not stable")
    ax.set_xlabel("κ̂ (assumed sensor gain; the true gain is 1)")
    ax.set_ylabel("RMS error after start-up, mm")
    ax.set_yscale("log")
    ax.set_title("Fig. 5 cell: miscalibrated sensor gain (outerloop.sweep)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print("wrote", args.out)
