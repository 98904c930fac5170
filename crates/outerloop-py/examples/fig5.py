"""The paper's Fig. 5 experiment from Python: the built-in cell, every law, one table."""
import outerloop

results = outerloop.run()  # the built-in fig5_cable scenario, all six laws, in parallel
for name, r in results.items():
    print(f"{name:12s} RMS {r.rms_error_m * 1e3:.3f} mm  max {r.max_error_m * 1e3:.3f} mm  {r.verdict}")

# The same cell with a slower camera: change a field of the dict and run again.
scenario = outerloop.default_scenario()
scenario["sensor"][0]["delay_ms"] = 60.0
slow = outerloop.run(scenario, laws=["pd-best", "adaptive+ff"])
print({name: round(r.rms_error_m * 1e3, 3) for name, r in slow.items()})
