#!/usr/bin/env python3
"""SciPy's answers for the pvrm crate's offline filters (pvrm/src/filter.rs, process.rs).

Generates signals from a fixed seed at the PVRM rig's rates (seed 5.4: IMU 100 Hz, F/T 400 Hz,
sEMG 1600 Hz) and writes pvrm/tests/fixtures/scipy_reference.json with:
- `scipy.signal.butter(4, fc, fs=fs, output='sos')` + `sosfiltfilt` (4 Hz and 15 Hz at 100 Hz,
  15 Hz at 400 Hz), and `numpy.gradient` of a filtered rate (the differentiation of seed 5.5);
- the sEMG chain of seed 5.5: `scipy.signal.detrend` (linear), `iirnotch(50, 30, fs=1600)` run
  with `filtfilt`, `butter(4, [10, 500], 'bandpass', fs=1600, output='sos')` + `sosfiltfilt`,
  rectification, and the 100 ms centred moving mean (`numpy.convolve(..., mode='same')`, 161
  samples) that pvrm judges the 70 % MVIC rule on.
The Rust test (`cargo test -p pvrm --test scipy_reference`) compares every sample to 1e-9.

    python3 -m venv /tmp/pvrm-venv && /tmp/pvrm-venv/bin/pip install numpy scipy
    /tmp/pvrm-venv/bin/python tests/reference/pvrm_reference.py
"""
import json
import pathlib

import numpy as np
import scipy
from scipy import signal

rng = np.random.default_rng(20261217)
out = {"generator": "tests/reference/pvrm_reference.py", "scipy": scipy.__version__,
       "numpy": np.__version__, "lowpass": [], "gradient": [], "emg": {}}


def lowpass_case(name, x, fc, fs):
    sos = signal.butter(4, fc, fs=fs, output="sos")
    y = signal.sosfiltfilt(sos, x)
    out["lowpass"].append({"name": name, "fs_hz": fs, "cutoff_hz": fc, "x": x.tolist(),
                           "y": y.tolist(), "sos": sos.tolist()})
    return y


# Kinematics at 100 Hz: a stretch-like angle rate with a sharp catch, gyro noise and bias.
t = np.arange(600) / 100.0
rate = 220.0 * np.clip(t - 1.0, 0, None) ** 0.5 * (t < 2.2) * np.exp(-np.clip(t - 2.0, 0, None) * 8)
rate = rate + rng.normal(0.0, 1.0, t.size) + 1.5
lowpass_case("gyro 4 Hz @ 100 Hz", rate, 4.0, 100.0)
y15 = lowpass_case("gyro 15 Hz @ 100 Hz", rate, 15.0, 100.0)
out["gradient"].append({"name": "d/dt of the 15 Hz rate", "dt_s": 0.01, "x": y15.tolist(),
                        "y": np.gradient(y15, 0.01).tolist()})
# Forces at 400 Hz.
t4 = np.arange(2000) / 400.0
force = 30.0 * np.tanh(3 * (t4 - 2.0)) + 5 * np.sin(2 * np.pi * 3 * t4) + rng.normal(0, 0.3, t4.size)
lowpass_case("Fz 15 Hz @ 400 Hz", force, 15.0, 400.0)

# sEMG at 1600 Hz: DC offset, drift, mains, baseline noise and a burst.
t16 = np.arange(2400) / 1600.0
burst = (t16 > 0.6) & (t16 < 0.9)
emg = (0.3 + 0.02 * t16 + 0.05 * np.sin(2 * np.pi * 50 * t16 + 0.4)
       + rng.normal(0, 0.005, t16.size) + burst * rng.normal(0, 0.3, t16.size))
d = signal.detrend(emg, type="linear")
b, a = signal.iirnotch(50.0, 30.0, fs=1600.0)
n = signal.filtfilt(b, a, d)
bp = signal.butter(4, [10.0, 500.0], btype="bandpass", fs=1600.0, output="sos")
band = signal.sosfiltfilt(bp, n)
rect = np.abs(band)
env = np.convolve(rect, np.ones(161) / 161, mode="same")
out["emg"] = {"fs_hz": 1600.0, "x": emg.tolist(), "detrended": d.tolist(),
              "notch_b": b.tolist(), "notch_a": a.tolist(), "notched": n.tolist(),
              "bandpass_sos": bp.tolist(), "band": band.tolist(), "rectified": rect.tolist(),
              "envelope_window": 161, "envelope": env.tolist()}

path = pathlib.Path(__file__).resolve().parents[2] / "pvrm" / "tests" / "fixtures" / "scipy_reference.json"
path.parent.mkdir(parents=True, exist_ok=True)
path.write_text(json.dumps(out, separators=(",", ":")) + "\n")
print(f"wrote {path} ({path.stat().st_size} bytes)")
