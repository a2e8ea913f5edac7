"""Model card of a StereoDRNet weight file: measured accuracy, learning curve, verdict.

One command regenerates every figure of ``weights/README.md``:

    python3 weights-tools/model_card.py --weights weights/drnet-default.safetensors \
        --log-dir DIR --threads 1

* accuracy: drnet_tools.evaluation's ``evaluate()`` on ``--synth-count`` held-out synthetic
  scenes (seeds synth.TEST_SEED_BASE.., ``--synth-size``, maxdisp = the file's config) and on
  the real pairs Motorcycle and Aloe, the weight file (alone, with the engine's mode window,
  sub-pixel refinement and median filter, and at other scales; ``card.run_evaluation``)
  beside OpenCV StereoSGBM on the same pairs;
* learning curve: ``DIR/train_log.csv`` (one row per ``--log-every`` steps, each the mean
  over those steps), ``DIR/val_log.csv`` and ``DIR/train.log`` (the run's config, arguments
  and checkpoint saves) as train.py writes them, binned every ``--window`` steps
  (drnet_tools/runlog.py);
  ``learning_curve.png`` when matplotlib is importable (skipped otherwise);
* the training step of the weight file: ``--step``, else the file's ``train_step``
  metadata (train.py ``--export`` writes it), else the checkpoint ``DIR/ckpt_latest.pt``
  when its tensors equal the file's (after rounding to the file's dtype), else the last
  checkpoint save logged before the file's modification time (stated as such in the card).

Writes ``README.md``, ``model_card.json`` (every figure, machine-readable) and the PNG into
``--out-dir`` (default: the weight file's folder). ``--reuse-eval`` takes the accuracy
figures from an existing ``model_card.json`` when it was made for the same file (same
SHA-256) and settings, so the card can be re-rendered in seconds (a method the card has
gained since is evaluated, alone, and added); ``--reuse-training`` takes
the training section from there too, for when the run's logs are gone. The card's prose is in
drnet_tools/card_template.md.

No path of the machine that ran the training goes into the outputs: the log folder is
written as ``DIR``.
"""
import argparse
import json
import os
import time

from drnet_tools.card import accuracy_table, card_methods, file_info, run_evaluation, write_card
from drnet_tools.runlog import build_training_section


def main(argv=None):
    p = argparse.ArgumentParser(description="Write the model card (README.md, model_card.json, learning_curve.png) "
                                            "of a StereoDRNet weight file")
    p.add_argument("--weights", required=True, help=".safetensors weight file")
    p.add_argument("--log-dir", default=None, help="the training run's --ckpt-dir (train_log.csv, val_log.csv, train.log)")
    p.add_argument("--out-dir", default=None, help="where to write the card (default: the weight file's folder)")
    p.add_argument("--synth-count", type=int, default=20, help="held-out synthetic test scenes")
    p.add_argument("--synth-size", type=int, nargs=2, default=[256, 512], metavar=("H", "W"))
    p.add_argument("--motorcycle-ndisp", type=int, default=64, help="SGBM disparity range on Motorcycle")
    p.add_argument("--window", type=int, default=100, help="learning-curve bin (steps; enlarged past 30 rows)")
    p.add_argument("--step", type=int, default=None, help="training step of the weight file (else detected)")
    p.add_argument("--hardware", default="1 thread (torch.set_num_threads(1), nice 19) of a 2-core x86-64 "
                                          "(Intel Xeon) cloud VM shared with other jobs, no GPU",
                   help="the training hardware, as written into the card")
    p.add_argument("--threads", type=int, default=1, help="torch/OpenCV CPU threads for the evaluation")
    p.add_argument("--device", default="cpu")
    p.add_argument("--reuse-eval", action="store_true",
                   help="take the accuracy figures from an existing model_card.json made for the same file and settings")
    p.add_argument("--no-eval", action="store_true", help="skip the accuracy evaluation (card without figures)")
    p.add_argument("--reuse-training", action="store_true",
                   help="take the training section (learning curve, history of the run) from an existing model_card.json "
                        "made for the same file, when the run's --log-dir is no longer there")
    a = p.parse_args(argv)

    out_dir = a.out_dir or os.path.dirname(os.path.abspath(a.weights))
    os.makedirs(out_dir, exist_ok=True)
    json_path = os.path.join(out_dir, "model_card.json")
    info = file_info(a.weights)
    cfg = info.get("config") or {}
    maxdisp = int(cfg.get("maxdisp", 96))

    cmd = f"python3 weights-tools/model_card.py --weights {info['file']}" + (" --log-dir DIR" if a.log_dir else "")
    if a.synth_count != 20:
        cmd += f" --synth-count {a.synth_count}"
    if list(a.synth_size) != [256, 512]:
        cmd += f" --synth-size {a.synth_size[0]} {a.synth_size[1]}"
    cmd += f" --threads {a.threads}"

    # the training section first: it may compare the file with the live checkpoint
    t0 = time.time()
    old_card = None
    if os.path.exists(json_path):
        with open(json_path) as f:
            old_card = json.load(f)
    same_file = bool(old_card) and old_card.get("weights", {}).get("sha256") == info["sha256"]
    if a.reuse_training:
        if not (same_file and old_card.get("training")):
            p.error(f"--reuse-training: {json_path} is missing or was made for another file")
        training = old_card["training"]
        cmd = old_card["command"].split(" --threads")[0] + f" --threads {a.threads}"
        print("reusing the training section of the existing model_card.json", flush=True)
    else:
        training = build_training_section(a.log_dir, a.weights, info["metadata"], a.window, a.step, a.hardware)
    print(f"training log: snapshot step {training['snapshot_step']} ({training['snapshot_step_source']}), "
          f"log to step {training['log_last_step']}, {len(training['curve'])} bins, {len(training['val'])} val rows",
          flush=True)

    settings = {"synth_count": a.synth_count, "synth_hw": list(a.synth_size), "maxdisp": maxdisp,
                "motorcycle_ndisp": a.motorcycle_ndisp}
    results, secs = None, None
    if a.reuse_eval and same_file:
        oe = old_card.get("evaluation", {})
        if all(oe.get(k) == v for k, v in settings.items()):
            results, secs = oe.get("results"), oe.get("seconds")
            missing = [m for m in card_methods() if m not in results]
            print("reusing the accuracy figures of the existing model_card.json"
                  + (f"; evaluating the methods it lacks: {', '.join(missing)}" if missing else ""), flush=True)
            if missing and not a.no_eval:
                if a.threads > 0:
                    import cv2
                    import torch
                    torch.set_num_threads(a.threads)
                    cv2.setNumThreads(a.threads)
                more, more_secs = run_evaluation(a.weights, a.synth_count, a.synth_size, maxdisp, a.device,
                                                 a.motorcycle_ndisp, only=missing)
                results, secs = {**results, **more}, (secs or 0) + more_secs
    if results is None and not a.no_eval:
        if a.threads > 0:
            import cv2
            import torch

            torch.set_num_threads(a.threads)
            cv2.setNumThreads(a.threads)
        print(f"evaluating {info['file']} and SGBM on {a.synth_count} synthetic scenes and Motorcycle ...", flush=True)
        results, secs = run_evaluation(a.weights, a.synth_count, a.synth_size, maxdisp, a.device, a.motorcycle_ndisp)
        print(f"evaluation took {secs:.0f} s", flush=True)
    card = write_card(out_dir, cmd, info, settings, a.threads, results, secs, training)
    if results:
        print(accuracy_table(results))
    png = ", " + os.path.join(out_dir, "learning_curve.png") if card["plot"] else ""
    print(f"wrote {os.path.join(out_dir, 'README.md')}, {json_path}{png}"
          + f" in {time.time() - t0:.0f} s", flush=True)
    return card


if __name__ == "__main__":
    main()
