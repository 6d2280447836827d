import argparse
import sys


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m ase_lsm.bench",
                                 description="ase_lsm benchmarks (measured figures)")
    sub = ap.add_subparsers(dest="cmd", required=True)
    from . import balance, lammps, order, rock, scale, throughput, walls, weak
    throughput.add_parser(sub)
    lammps.add_parser(sub)
    weak.add_parser(sub)
    scale.add_parser(sub)
    walls.add_parser(sub)
    rock.add_parser(sub)
    order.add_parser(sub)
    balance.add_parser(sub)
    try:
        from . import accuracy
        accuracy.add_parser(sub)
    except ImportError:
        pass
    args = ap.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
