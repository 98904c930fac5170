"""A vision process feeding `outerloop drive`: each camera field's measurement is sent as an
OLS1 sample with its age (capture to sending, on this process's own clock), so no clock needs
to be shared with the driver.

    outerloop drive CONFIG.toml             # with rsi.sensor_listen = "127.0.0.1:49153"
    python vision_feed.py --fields 500      # this process: 50 fields per second

`measure()` stands for your image processing (OpenCV, a vision model): it returns the tool's
position relative to the object in the sensor frame (eq. 11), m, or None when it sees nothing.
"""
import argparse
import time

import outerloop

p = argparse.ArgumentParser()
p.add_argument("--address", default="127.0.0.1:49153")
p.add_argument("--period-ms", type=float, default=20.0)
p.add_argument("--fields", type=int, default=500)
args = p.parse_args()


def measure(image):
    """Your image processing: here, the tool sits on the line."""
    return [0.0, 0.0, 0.0]


camera = outerloop.SensorSender(args.address, sensor=0)
next_field = time.monotonic_ns()
for _ in range(args.fields):
    next_field += int(args.period_ms * 1e6)
    time.sleep(max(0.0, (next_field - time.monotonic_ns()) * 1e-9))
    captured = time.monotonic_ns()  # the middle of the exposure, on this clock
    image = None  # grab the frame here
    s = measure(image)
    age = time.monotonic_ns() - captured  # capture → sending, this clock only
    if s is None:
        camera.send_lost(age_ns=age)
    else:
        camera.send_position(s, age_ns=age)
