"""`ros2 run pripg_learner_node export --policy P.pt --onnx P.onnx`: a policy file as ONNX.

Writes the deterministic actor (modules/onnx_export.py: u = scale * tanh(mu_theta(s)) + bias)
as an ONNX model, runs it in onnxruntime against PyTorch on --check observations and prints
the largest absolute difference of the actions; exit code 1 when it exceeds --tolerance, 2 on
a user error (one line). `go2 --policy P.onnx` deploys the file through onnxruntime.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="ros2 run pripg_learner_node export",
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter,
                                description="Export a policy file's deterministic actor as ONNX.")
    p.add_argument("--policy", required=True, metavar="FILE", help="policy file (pripg-policy-v1, e.g. policy_best.pt)")
    p.add_argument("--onnx", required=True, metavar="FILE", help="ONNX file to write")
    p.add_argument("--check", type=int, default=1000, metavar="N",
                   help="observations to compare onnxruntime and PyTorch on (0: no check)")
    p.add_argument("--tolerance", type=float, default=1e-5,
                   help="largest absolute action difference (m/s) the check accepts")
    return p


def run(flags: argparse.Namespace) -> int:
    from pripg_learner_node.modules.onnx_export import export_onnx, max_abs_difference
    from pripg_learner_node.modules.policy_file import load_policy

    if flags.check < 0:
        raise ValueError(f"--check must be >= 0, got {flags.check}")
    out = Path(flags.onnx)
    if out.suffix.lower() != ".onnx":
        raise ValueError(f"--onnx {out}: the file name must end in .onnx")
    if not out.parent.is_dir():
        raise ValueError(f"--onnx {out}: no folder {out.parent}")
    actor, meta = load_policy(flags.policy)
    export_onnx(actor, meta, out)
    print(f"wrote {out} ({meta.get('algo')}, {meta.get('env_steps')} env steps, obs_dim {meta['obs_dim']}, "
          f"action_dim {meta['action_dim']})")
    if flags.check == 0:
        return 0
    diff = max_abs_difference(actor, out, flags.check)
    print(f"max |onnxruntime - torch| over {flags.check} observations: {diff:.3g} (tolerance {flags.tolerance:g})")
    if diff > flags.tolerance:
        print(f"export: error: the ONNX model differs from PyTorch by {diff:.3g} > {flags.tolerance:g}",
              file=sys.stderr)
        return 1
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    from pripg_learner_node.modules.policy_file import CheckpointError

    flags = build_parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        return run(flags)
    except (ValueError, CheckpointError, OSError) as err:
        msg = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        print(f"export: error: {msg}", file=sys.stderr)
        return 2
