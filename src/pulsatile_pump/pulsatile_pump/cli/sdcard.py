"""sdcard: write and check PUMP.TBL, the period the firmware plays from an SD card at power-up.

    sdcard write --model config/model.yaml --waveform config/waveforms/fistula_paper.yaml \\
        --mode paper --out PUMP.TBL
    sdcard write --waveform my.yaml --mode ilc-table learned.npy --rate-hz 1000 --out PUMP.TBL
    sdcard read PUMP.TBL [--ceiling 0.5] [--four-quadrant]

`write` computes the feed-forward duty table with the core controllers (no ROS, no rig: the
card plays open loop, so the table is the controller's first one), clips it to the model's
actuator and writes the file with the actuator's limits. `ilc-table FILE.npy` writes a table
learned on the rig instead (duty fractions, one period). `read` prints the header and checks
the file as the firmware would; it exits with 1 when the firmware would refuse it.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from ..core.control.modes import make_controller
from ..core.errors import InfeasibleWaveformError, PumpConfigError
from ..core.model import PumpModel
from ..core.paths import config_file
from ..core.waveform import FourierWaveform
from ..protocol.sdtable import (
    DEFAULT_CAPACITY,
    FILE_NAME,
    MAX_RATE_HZ,
    MIN_RATE_HZ,
    SdTableError,
    decode_sdtable,
    encode_sdtable,
    from_duty,
    rate_ok,
)
from .file_checks import check_files

REFUSED = 1
BAD_INPUT = 2
CONTROLLER_MODES = ("paper", "inversion", "ilc")


def feedforward_table(args: argparse.Namespace, model: PumpModel) -> np.ndarray:
    """One period of duty fractions for the mode asked, clipped to the actuator."""
    mode, *rest = args.mode
    waveform = FourierWaveform.from_yaml(args.waveform) if args.waveform else None
    if mode == "ilc-table":
        if len(rest) != 1:
            raise PumpConfigError("--mode ilc-table", " ".join(args.mode), "ilc-table FILE.npy")
        duty = np.load(rest[0], allow_pickle=False).astype(float).ravel()
        if waveform is not None and duty.size != round(waveform.period_s * args.rate_hz):
            raise PumpConfigError(
                "ilc-table length", duty.size,
                f"{round(waveform.period_s * args.rate_hz)} samples (period {waveform.period_s} s "
                f"at {args.rate_hz} Hz)",
            )
        return model.actuator.clip(duty)
    if mode not in CONTROLLER_MODES or rest:
        raise PumpConfigError("--mode", " ".join(args.mode), "paper, inversion, ilc or ilc-table FILE.npy")
    if waveform is None:
        raise PumpConfigError("--waveform", None, f"a waveform YAML for mode {mode}")
    controller = make_controller(mode, model, waveform, float(args.rate_hz))
    return model.actuator.clip(np.asarray(controller.table(), dtype=float))


def write(args: argparse.Namespace) -> int:
    if not rate_ok(args.rate_hz):  # before the controller is built for it
        allowed = f"{MIN_RATE_HZ}..{MAX_RATE_HZ} Hz dividing 16 MHz exactly"
        raise PumpConfigError("--rate-hz", args.rate_hz, allowed)
    model = PumpModel.load(args.model or config_file("model.yaml"))
    duty = feedforward_table(args, model)
    if duty.size > DEFAULT_CAPACITY:
        raise PumpConfigError(
            "table length", duty.size,
            f"<= {DEFAULT_CAPACITY} samples (the firmware's PP_TABLE_CAPACITY): use a lower --rate-hz",
        )
    actuator = model.actuator
    table = from_duty(
        duty, args.rate_hz, offset_duty=args.offset_duty, duty_min=actuator.duty_min,
        duty_max=actuator.duty_max, slew_duty_per_s=args.max_duty_slew_per_s,
    )
    data = encode_sdtable(table)
    decode_sdtable(data, four_quadrant=actuator.quadrants == 4)  # what the default firmware will say
    out = Path(args.out)
    out.write_bytes(data)
    print(f"wrote {out} ({len(data)} bytes): {json.dumps(table.describe())}")
    if out.name.upper() != FILE_NAME:
        print(f"note: the firmware reads {FILE_NAME} from the card's root directory; rename the file")
    return 0


def read(args: argparse.Namespace) -> int:
    data = Path(args.file).read_bytes()
    ceiling_q15 = round(args.ceiling * 32767)
    try:
        table = decode_sdtable(data, DEFAULT_CAPACITY, ceiling_q15, args.four_quadrant)
    except SdTableError as err:
        print(f"{args.file}: {err}")
        return REFUSED
    print(json.dumps({"file": args.file, "bytes": len(data), "verdict": "ok", **table.describe()}, indent=1))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sdcard", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    w = sub.add_parser("write", help="compute a feed-forward table and write PUMP.TBL")
    w.add_argument("--model", help="pump model YAML (default config/model.yaml)")
    w.add_argument("--waveform", help="flow waveform YAML (l/min)")
    w.add_argument("--mode", nargs="+", required=True, metavar="MODE",
                   help="paper | inversion | ilc | ilc-table FILE.npy")
    w.add_argument("--rate-hz", type=int, default=1000, help="table rate (250..4000, dividing 16 MHz)")
    w.add_argument("--offset-duty", type=float, default=0.0, help="duty offset added by the firmware")
    w.add_argument("--max-duty-slew-per-s", type=float, default=0.0, help="slew limit, fraction/s (0 = none)")
    w.add_argument("--out", default=FILE_NAME, help=f"file to write (default {FILE_NAME})")
    w.set_defaults(run=write)
    r = sub.add_parser("read", help="print a PUMP.TBL header and check it as the firmware would")
    r.add_argument("file")
    r.add_argument("--ceiling", type=float, default=1.0, help="the build's PP_DUTY_CEILING_Q15 as a fraction")
    r.add_argument("--four-quadrant", action="store_true", help="check for the H-bridge build")
    r.set_defaults(run=read)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:  # `read` takes a binary table (checked by its reader); `write` a model and a waveform
        check_files(model=getattr(args, "model", None), waveform=getattr(args, "waveform", None))
        return args.run(args)
    except (PumpConfigError, InfeasibleWaveformError, SdTableError, OSError, ValueError) as err:
        print(f"sdcard: {err}", file=sys.stderr)
        return BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
