"""``roboloc dataset convert NAME SOURCE --output OUT``: public datasets into roboloc logs."""

from __future__ import annotations

import argparse

__all__ = ["DATASETS", "add_arguments", "run"]

#: dataset name -> what SOURCE is
DATASETS: dict[str, str] = {
    "mrclam": "an MRCLAM dataset folder (RobotN_*.dat, Landmark_Groundtruth.dat, Barcodes.dat)",
    "labyrinth": "the Labyrinth UWB folder (Indoor_UWB_Input.txt, Indoor_UWB_GT.txt)",
    "plaza": "a CMU Plaza .mat file (GT, DR, TD, TL arrays)",
    "broad": "a BROAD trial .hdf5 file (imu_gyr, imu_acc, imu_mag, opt_quat, movement)",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Convert a public dataset into OUT/log.mcap, OUT/truth.tum, the landmark or beacon map "
        "(BROAD: OUT/truth_movement.tum, the samples it scores) and OUT/config.yaml, so that "
        "`roboloc run OUT/config.yaml --bag OUT/log.mcap` runs it "
        "(docs/datasets.md)."
    )
    actions = parser.add_subparsers(dest="action", required=True)
    convert = actions.add_parser("convert", help="convert a dataset")
    convert.add_argument("dataset", choices=sorted(DATASETS), help="which dataset")
    convert.add_argument(
        "source", help="; ".join(f"{name}: {what}" for name, what in DATASETS.items())
    )
    convert.add_argument("--output", "-o", required=True, help="the output folder")
    convert.add_argument("--robot", type=int, help="MRCLAM: the robot number (1-5)")
    convert.add_argument(
        "--odometry-only",
        action="store_true",
        help="MRCLAM: a config.yaml that fuses the odometry only (dead reckoning)",
    )
    convert.add_argument("--quiet", "-q", action="store_true", help="no summary")


def run(args: argparse.Namespace) -> int:
    from roboloc import datasets
    from roboloc.errors import ConfigError

    name = args.dataset
    if name != "mrclam" and args.robot is not None:
        raise ConfigError(f"--robot is an MRCLAM option; the {name} dataset has one robot.")
    if name != "mrclam" and args.odometry_only:
        raise ConfigError(f"--odometry-only is an MRCLAM option, not one of {name}.")
    if name == "mrclam":
        if args.robot is None:
            raise ConfigError("roboloc dataset convert mrclam needs --robot N (1-5).")
        result = datasets.convert_mrclam(
            args.source, args.robot, args.output, odometry_only=args.odometry_only
        )
    elif name == "broad":
        result = datasets.convert_broad(args.source, args.output)
    elif name == "labyrinth":
        result = datasets.convert_labyrinth(args.source, args.output)
    else:
        result = datasets.convert_plaza(args.source, args.output)
    if not args.quiet:
        print(f"wrote {result.messages} messages to {result.log}")
        where = f"map {result.map}" if result.map is not None else "no map"
        print(f"truth {result.truth}, {where}, config {result.config}")
        if result.scored_truth is not None:
            print(f"scored samples only: {result.scored_truth} (evaluate against this one)")
        for reason, count in sorted(result.dropped.items()):
            print(f"dropped {count}: {reason}")
        for key, value in result.notes.items():
            print(f"{key}: {value}")
        print(f"run: roboloc run {result.config} --bag {result.log} --output est.tum")
    return 0
