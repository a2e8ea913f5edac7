"""Train StereoDRNet on synthetic scenes (or SceneFlow / KITTI / Middlebury); the losses, data,
checkpoints and options are described in drnet_tools/training.py and `--help`.

    python3 weights-tools/train.py --ckpt-dir RUN --feature-blocks 1 4 2 --maxdisp 96 \
        --crop 192 320 --batch 1 --threads 1
"""
from drnet_tools.training import parse_args, train


def main(argv=None):
    return train(parse_args(argv))


if __name__ == "__main__":
    main()
