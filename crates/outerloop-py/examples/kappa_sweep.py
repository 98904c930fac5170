"""κ̂ (the sensor gain the law assumes, eq. 13) swept on the Fig. 5 cell for eq. 6, eq. 6 with
its start-up step smoothed (Sect. IV-D) and the recommended law, beside the certificate's
stable range; plotted with matplotlib.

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
eq6 = next(law for law in scenario["law"] if law["name"] == "eq6")
scenario["law"].append(dict(eq6, name="eq6,smooth", smoothing=True))
names = [law["name"] for law in scenario["law"]]
kappas = np.round(np.arange(0.5, 3.01, 0.25), 2)
curves = {}
certified = {}
for law in ["eq6", "eq6,smooth", "adaptive+ff"]:
    i = names.index(law)
    points = outerloop.sweep(scenario, f"law.{i}.kappa", kappas, laws=[law])  # in parallel
    curves[law] = [(k, r[law].rms_error_m, r[law].verdict) for k, r in points]
    limit = outerloop.certify(dict(scenario, law=[scenario["law"][i]]))[law]
    certified[law] = limit
    if limit["stable"]:
        print(f"{law}: certified stable for κ̂ in [{limit['kappa_min']:.2f}, {limit['kappa_max']:.2f}]")
    else:
        print(f"{law}: not certified ({limit['note']})")
    for k, rms, verdict in curves[law]:
        shown = f"{rms * 1e3:8.3f} mm" if rms is not None else "       —"
        print(f"  κ̂ = {k:4.2f}: RMS {shown}  {verdict}")

if not args.no_plot:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 5))
    styles = {"eq6": dict(marker="o", lw=4, alpha=0.5), "eq6,smooth": dict(marker="s", ls="--"),
              "adaptive+ff": dict(marker="^")}
    for n, (law, pts) in enumerate(curves.items()):
        k = [x[0] for x in pts]
        rms = [x[1] * 1e3 if x[2] == "stable" and x[1] is not None else np.nan for x in pts]
        line, = ax.plot(k, rms, label=law, **styles[law])
        bad = [x[0] for x in pts if x[2] != "stable"]
        if bad:
            ax.plot(bad, [3.0 - 0.3 * n] * len(bad), "x", ms=9, color=line.get_color(),
                    label=f"{law}: diverged")
    c = certified["eq6"]
    if c["stable"]:
        ax.axvspan(c["kappa_min"], c["kappa_max"], color="0.9", zorder=0,
                   label=f"eq6 certified (small-signal): κ̂ ≤ {c['kappa_max']:.2f}")
    ax.set_xlabel("κ̂ (assumed sensor gain; the true gain is 1)")
    ax.set_ylabel("RMS error after start-up, mm")
    ax.set_yscale("log")
    ax.set_title("Fig. 5 cell: miscalibrated sensor gain (outerloop.sweep)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=3, fontsize=8)
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print("wrote", args.out)
