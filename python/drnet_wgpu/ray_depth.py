"""Depth for many stereo pairs on a Ray cluster: a Ray Data pipeline whose workers each hold
one Engine (one actor per GPU where the cluster has GPUs), writing `drnet-wgpu infer`'s KITTI
16-bit disparity PNGs.

    import ray, drnet_wgpu.ray_depth as rd
    ray.init()                                   # or ray.init(address="auto") on a cluster
    pairs = rd.read_pairs(list_file="pairs.txt")  # or left_dir=..., right_dir=...
    summary = rd.run(pairs, "out/", workers=2, engine={"scale": 1.0})
    print(summary["pairs_per_s"], summary["failed"])

Nothing is lost on a failure: a pair whose images cannot be read is reported with its error;
a pair the device fails on is retried on a fresh engine (`retries` times); a worker process that
dies has its batch run again on a restarted worker (Ray Data's actor fault tolerance); and
every pair the pipeline did not return is named in the summary as lost. The recipe:
docs/python.md. Needs Ray Data (pip install "ray[data]").
"""

import os
import sys
import time
from pathlib import Path
from typing import Any, Dict, Iterable, List, Optional, Sequence, Tuple

import numpy as np

import drnet_wgpu as dw

Pair = Tuple[str, str, str]  # (output stem, left image, right image)


def flat_name(name: str) -> str:
    """The output stem of a pair name, as the command line makes it: folders flattened with '_'."""
    s = "".join("_" if c in "/\\:" or ord(c) < 32 else c for c in name).strip("_")
    return s or "pair"


def read_pairs(list_file: Optional[str] = None, left_dir: Optional[str] = None, right_dir: Optional[str] = None) -> List[Pair]:
    """The pairs `drnet-wgpu infer --list FILE` or `--left-dir L --right-dir R` would run, with
    the output stems it would write (`<stem>_disp.png`)."""
    if list_file is not None:
        return [(flat_name(n), l, r) for n, l, r in dw.read_pair_list(list_file)]
    if left_dir is None or right_dir is None:
        raise ValueError("give list_file, or left_dir and right_dir")
    exts = {".png", ".jpg", ".jpeg"}
    lefts = sorted(p for p in Path(left_dir).iterdir() if p.is_file() and p.suffix.lower() in exts)
    if not lefts:
        raise ValueError(f"no PNG or JPEG images in '{left_dir}'")
    pairs = []
    for l in lefts:
        r = Path(right_dir) / l.name
        if not r.is_file():
            raise ValueError(f"no right image for '{l}': '{r}' does not exist (pairs are matched by file name)")
        pairs.append((flat_name(l.stem), str(l), str(r)))
    return pairs


class DepthWorker:
    """A Ray Data worker (a callable class: Ray makes one per actor): one Engine, pairs in,
    KITTI disparity PNGs out, one result row a pair (name, ok, error, attempts, seconds, worker).

    fail_once: a test hook: the worker process exits the first time it meets the pair of that
    stem (a marker file beside the outputs records it), to show a dead worker loses nothing.
    """

    def __init__(self, out_dir: str, engine: Optional[Dict[str, Any]] = None, retries: int = 1, fail_once: Optional[str] = None):
        self.out = Path(out_dir)
        self.engine_kwargs = dict(engine or {})
        self.engine = dw.Engine(**self.engine_kwargs)
        self.retries = retries
        self.fail_once = fail_once
        self.worker = f"{os.uname().nodename}:{os.getpid()}"

    def _one(self, name: str, left: str, right: str) -> Tuple[bool, str, int]:
        attempts = 0
        while True:
            attempts += 1
            try:
                if self.fail_once == name:
                    marker = self.out / f".{name}.failed-once"
                    if not marker.exists():
                        marker.touch()
                        os._exit(3)
                l, r = dw.load_image(left), dw.load_image(right)
                out = self.engine.infer(l, r)
                self.out.mkdir(parents=True, exist_ok=True)
                dw.write_disparity(self.out / f"{name}_disp.png", out["disparity"])
                return True, "", attempts
            except dw.DeviceError as e:  # the device failed or was lost: a fresh engine, again
                if attempts > self.retries:
                    return False, f"{type(e).__name__}: {e}", attempts
                self.engine = dw.Engine(**self.engine_kwargs)
            except (ValueError, OSError) as e:  # the pair itself: no retry helps
                return False, f"{type(e).__name__}: {e}", attempts

    def __call__(self, batch: Dict[str, np.ndarray]) -> Dict[str, np.ndarray]:
        rows: Dict[str, list] = {k: [] for k in ("name", "ok", "error", "attempts", "seconds", "worker")}
        for name, left, right in zip(batch["name"], batch["left"], batch["right"]):
            t = time.perf_counter()
            ok, err, attempts = self._one(str(name), str(left), str(right))
            for k, v in zip(rows, (str(name), ok, err, attempts, time.perf_counter() - t, self.worker)):
                rows[k].append(v)
        return {k: np.array(v, dtype=object if k in ("name", "error", "worker") else None) for k, v in rows.items()}


def run(
    pairs: Sequence[Pair],
    out_dir: str,
    workers: int = 2,
    gpus_per_worker: float = 0.0,
    engine: Optional[Dict[str, Any]] = None,
    batch_size: int = 1,
    retries: int = 1,
    progress: bool = True,
    fail_once: Optional[str] = None,
) -> Dict[str, Any]:
    """Runs `pairs` ((stem, left, right) as read_pairs gives them) on the Ray cluster this
    process is connected to (ray.init) and returns the summary.

    workers: actors, each with one Engine(**engine) (its device opened and self-checked once);
    gpus_per_worker: 1 for an actor per GPU (0 on CPU-only clusters: each actor then takes one
    CPU); batch_size: pairs per call. progress: a line per pair as results come back.
    Summary: "pairs", "ok", "failed" (stem -> error), "lost" (stems no result came back for),
    "retried" (stems that took more than one attempt), "seconds", "pairs_per_s", "workers"
    (pairs per worker), "out".
    """
    import ray

    if not pairs:
        raise ValueError("no pairs to run")
    stems = [p[0] for p in pairs]
    if len(set(stems)) != len(stems):
        dup = sorted({s for s in stems if stems.count(s) > 1})
        raise ValueError(f"two pairs would write the same output files: {', '.join(dup)}")
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    ds = ray.data.from_items([{"name": n, "left": l, "right": r} for n, l, r in pairs], override_num_blocks=len(pairs))
    worker_args: Dict[str, Any] = {"num_cpus": 0 if gpus_per_worker else 1}
    if gpus_per_worker:
        worker_args["num_gpus"] = gpus_per_worker
    results = ds.map_batches(
        DepthWorker,
        fn_constructor_kwargs={"out_dir": str(out_dir), "engine": engine, "retries": retries, "fail_once": fail_once},
        batch_size=batch_size,
        batch_format="numpy",
        compute=ray.data.ActorPoolStrategy(size=workers),
        **worker_args,
    )
    done: Dict[str, Dict[str, Any]] = {}
    for row in results.iter_rows():
        done[str(row["name"])] = row
        if progress:
            n, secs = len(done), time.perf_counter() - t0
            status = "ok" if row["ok"] else f"FAILED ({row['error']})"
            print(f"[{n}/{len(pairs)}] {row['name']}: {status}, {row['seconds']:.2f} s on {row['worker']} ({n / secs:.2f} pairs/s)", file=sys.stderr, flush=True)
    secs = time.perf_counter() - t0
    per_worker: Dict[str, int] = {}
    for r in done.values():
        per_worker[str(r["worker"])] = per_worker.get(str(r["worker"]), 0) + 1
    summary = {
        "pairs": len(pairs),
        "ok": sum(bool(r["ok"]) for r in done.values()),
        "failed": {n: str(r["error"]) for n, r in done.items() if not r["ok"]},
        "lost": [s for s in stems if s not in done],
        "retried": sorted(n for n, r in done.items() if int(r["attempts"]) > 1),
        "seconds": secs,
        "pairs_per_s": len(done) / secs,
        "workers": per_worker,
        "out": str(out_dir),
    }
    return summary


def format_summary(s: Dict[str, Any]) -> str:
    """The summary as lines for a person."""
    lines = [f"{s['ok']} of {s['pairs']} pairs in {s['seconds']:.1f} s ({s['pairs_per_s']:.2f} pairs/s) on {len(s['workers'])} workers; outputs in {s['out']}"]
    lines += [f"  {w}: {n} pairs" for w, n in sorted(s["workers"].items())]
    lines += [f"failed: {n}: {e}" for n, e in sorted(s["failed"].items())]
    lines += [f"lost (no result came back): {n}" for n in s["lost"]]
    if s["retried"]:
        lines.append(f"retried: {', '.join(s['retried'])}")
    return "\n".join(lines)
