"""Write the golden test files of the Rust engine (tests/data/<case>.{weights,golden}.safetensors).

    python3 weights-tools/golden.py                 # into tests/data/
    python3 weights-tools/golden.py --out DIR       # elsewhere (the tests compare bytes)

The cases and how each file is made: drnet_tools/golden.py and tests/data/README.md.
"""
import argparse

from drnet_tools import golden


def main(argv=None):
    ap = argparse.ArgumentParser(description="write the golden test files")
    ap.add_argument("--out", default=golden.DEFAULT_OUT, help="output folder (default tests/data)")
    ap.add_argument("--case", action="append", help="only this case (repeatable)")
    args = ap.parse_args(argv)
    for case in golden.CASES:
        if args.case and case["name"] not in args.case:
            continue
        golden.generate(case, args.out)


if __name__ == "__main__":
    main()
