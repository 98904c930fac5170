"""The paper's Fig. 5 experiment from Python: the built-in cell, every law, one table."""
import outerloop

results = outerloop.run()  # the built-in fig5_cable scenario, all six laws, in parallel
for name, r in results.items():
    print(f"{name:12s} RMS {r.rms_error_m * 1e3:.3f} mm  max {r.max_error_m * 1e3:.3f} mm  {r.verdict}")

# The same cell with a slower camera: change a field of the dict and run again. (A run that
# diverged has no RMS: None, as null in summary.json.)
scenario = outerloop.default_scenario()
scenario["sensor"][0]["delay_ms"] = 60.0
for name, r in outerloop.run(scenario, laws=["pd-best", "adaptive+ff"]).items():
    print(f"60 ms: {name:12s} {r.verdict:9s} RMS", r.rms_error_m and round(r.rms_error_m * 1e3, 3), r.fault or "")
