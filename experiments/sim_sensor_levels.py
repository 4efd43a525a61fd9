"""The simulator camera's levels that the real-image degradations take (``guidenav.eval.degradations``).

``python experiments/sim_sensor_levels.py --json OUT`` walks the default town's block sidewalk at
the controller's ``v_max`` with ``gait,motionblur`` at noon, dusk and night, one renderer each,
and records per frame the length of the sensor's motion blur (the image-plane motion of the
centre point times the shutter fraction, on the 320-px frame) and the sensor's total exposure
and gain. The first frames, while the gait and the blur have no previous frame, are left out.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

import guidenav.sim.sensor as sensor_module
from guidenav.control.controller import ControllerConfig
from guidenav.output_paths import add_force_flag, claim_for_script
from guidenav.provenance import source_commit
from guidenav.sim.conditions import parse_conditions
from guidenav.sim.render import CameraConfig, TownRenderer
from guidenav.sim.world import TownConfig, generate_town

CONDITIONS = ("noon,gait,motionblur", "dusk,gait,motionblur", "night,gait,motionblur")
SETTLING_FRAMES = 5


def _blur_recorder(lengths: list[float]):
    """``sensor.smear`` that also records each blur's length (px) before it is capped."""
    smear = sensor_module.smear

    def recording(image, motion_px, max_px):
        lengths.append(float(np.hypot(*motion_px)))
        return smear(image, motion_px, max_px)

    return recording


def measure(frames: int, speed_m_s: float) -> list[dict]:
    town = generate_town(TownConfig())
    cfg = town.config
    x0, y = cfg.pitch_m + 8.0, 3 * cfg.pitch_m + cfg.walk_offset_m
    step_m = 0.1 * speed_m_s  # 10 Hz frames
    rows = []
    original = sensor_module.smear
    try:
        for text in CONDITIONS:
            lengths: list[float] = []
            sensor_module.smear = _blur_recorder(lengths)
            exposures, gains = [], []
            with TownRenderer(town, parse_conditions(text), CameraConfig(), seed=3) as renderer:
                for k in range(frames):
                    renderer.render(x0 + step_m * k, y, 0.0, time_s=0.1 * k)
                    exposures.append(renderer.sensor.exposure)
                    gains.append(renderer.sensor.gain)
            # smear is called only for frames with a previous one, so its list is one shorter
            blur = np.array(lengths[SETTLING_FRAMES - 1 :])
            rows.append(
                {
                    "conditions": text,
                    "frames": frames - SETTLING_FRAMES,
                    "blur_px_p50": round(float(np.median(blur)), 2),
                    "blur_px_p95": round(float(np.percentile(blur, 95)), 2),
                    "blur_px_max": round(float(blur.max()), 2),
                    "exposure_p50": round(float(np.median(exposures[SETTLING_FRAMES:])), 2),
                    "gain_p50": round(float(np.median(gains[SETTLING_FRAMES:])), 2),
                }
            )
    finally:
        sensor_module.smear = original
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="experiments/sim_sensor_levels.py", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--frames", type=int, default=80, help="frames per condition")
    parser.add_argument("--json", type=Path, default=None, help="write the rows as JSON here")
    add_force_flag(parser)
    args = parser.parse_args(argv)
    if args.frames < SETTLING_FRAMES + 5:
        parser.error(f"--frames must be at least {SETTLING_FRAMES + 5}")
    json_out = claim_for_script(parser.prog, args.json, "--json", force=args.force)
    speed = ControllerConfig().v_max
    rows = measure(args.frames, speed)
    print(f"walk at {speed} m/s, {CameraConfig().width}x{CameraConfig().height}, 10 Hz")
    for row in rows:
        print(json.dumps(row))
    if json_out is not None:
        report = {"speed_m_s": speed, "rows": rows, "commit": source_commit()}
        json_out.write_text(json.dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
