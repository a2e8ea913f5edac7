#!/usr/bin/env python3
"""Disparity for many stereo pairs on a Ray cluster: a Ray Data pipeline, one Engine per worker
(an actor per GPU where there are GPUs), KITTI 16-bit disparity PNGs out (<stem>_disp.png, as
`drnet-wgpu infer --outputs disp` names and writes them), a line per pair and a summary.

  python python/examples/ray_depth.py --list pairs.txt --out out/ --workers 2
  python python/examples/ray_depth.py --left-dir image_2 --right-dir image_3 --out out/ --address auto --gpus-per-worker 1
  python python/examples/ray_depth.py --list pairs.txt --out one/ --one-process     (the same pairs in this process, for comparison)

Without --address a local Ray cluster of --workers CPUs is started for the run and stopped
after it. Exit code 1 when a pair failed or was lost (each is named), 2 for bad usage.
Needs `pip install "ray[data]"` and drnet_wgpu (scripts/install-python.sh). docs/python.md.
"""

import argparse
import json
import sys
import time

import drnet_wgpu as dw
from drnet_wgpu import ray_depth as rd


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--list", help="list file: 'left right [gt]' a line, as drnet-wgpu infer --list")
    src.add_argument("--left-dir", help="folder of left images (matched with --right-dir by file name)")
    ap.add_argument("--right-dir")
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--workers", type=int, default=2, help="actors, one Engine each (default 2)")
    ap.add_argument("--gpus-per-worker", type=float, default=0.0, help="1: an actor per GPU (default 0: CPU workers)")
    ap.add_argument("--address", help="a running cluster (ray.init(address=...)); default: a local one for this run")
    ap.add_argument("--scale", default="1", help="the engine's scale: a number or auto (default 1)")
    ap.add_argument("--weights", help="weight file (default: the built-in default weights)")
    ap.add_argument("--batch-size", type=int, default=1)
    ap.add_argument("--retries", type=int, default=1, help="retries of a pair the device fails on (default 1)")
    ap.add_argument("--one-process", action="store_true", help="no Ray: the pairs one after another in this process")
    ap.add_argument("--json", help="write the summary as JSON")
    a = ap.parse_args()
    if a.left_dir and not a.right_dir:
        ap.error("--left-dir needs --right-dir")
    try:
        pairs = rd.read_pairs(list_file=a.list, left_dir=a.left_dir, right_dir=a.right_dir)
    except (ValueError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    engine = {"scale": a.scale if a.scale == "auto" else float(a.scale), "weights": a.weights}
    if a.one_process:
        summary = one_process(pairs, a.out, engine)
    else:
        import ray

        started = a.address is None
        ray.init(address=a.address, num_cpus=a.workers if started else None, include_dashboard=False)
        try:
            summary = rd.run(pairs, a.out, workers=a.workers, gpus_per_worker=a.gpus_per_worker, engine=engine, batch_size=a.batch_size, retries=a.retries)
        finally:
            ray.shutdown()
    print(rd.format_summary(summary))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(summary, f, indent=2)
    return 1 if summary["failed"] or summary["lost"] else 0


def one_process(pairs, out, engine_kwargs):
    """The same work in this process with one Engine: the baseline of the cluster's throughput."""
    t0 = time.perf_counter()
    w = rd.DepthWorker(out, engine_kwargs)
    rows = []
    for i, (name, l, r) in enumerate(pairs):
        res = w({"name": [name], "left": [l], "right": [r]})
        row = {k: v[0] for k, v in res.items()}
        rows.append(row)
        n, secs = i + 1, time.perf_counter() - t0
        print(f"[{n}/{len(pairs)}] {name}: {'ok' if row['ok'] else 'FAILED (' + row['error'] + ')'}, {row['seconds']:.2f} s ({n / secs:.2f} pairs/s)", file=sys.stderr)
    secs = time.perf_counter() - t0
    return {
        "pairs": len(pairs), "ok": sum(bool(r["ok"]) for r in rows), "failed": {r["name"]: r["error"] for r in rows if not r["ok"]},
        "lost": [], "retried": [r["name"] for r in rows if r["attempts"] > 1], "seconds": secs, "pairs_per_s": len(rows) / secs,
        "workers": {str(rows[0]["worker"]): len(rows)} if rows else {}, "out": str(out),
    }


if __name__ == "__main__":
    sys.exit(main())
