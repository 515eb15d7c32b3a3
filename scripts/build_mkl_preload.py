"""Builds the MKL Intel-path library (``torchrl_bies.mkl_dispatch``) as a file, for ``LD_PRELOAD`` in a process
that cannot import ``torchrl_bies`` before torch (an older checkout regenerating the first edition's data).

    python scripts/build_mkl_preload.py /tmp/libmkl_intel_dispatch.so
    LD_PRELOAD=/tmp/libmkl_intel_dispatch.so python examples/generate_datasets.py --env hopper --level medium
"""
from __future__ import annotations

import argparse

from torchrl_bies.mkl_dispatch import build


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("out", help="the shared library to write")
    print(build(parser.parse_args().out))


if __name__ == "__main__":
    main()
