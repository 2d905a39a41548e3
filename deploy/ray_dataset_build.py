#!/usr/bin/env python3
"""Build a medirl dataset as N Ray tasks, then merge the parts.

Each task runs `medirl dataset build ... --part I/N` on a Ray worker; the driver then runs
`medirl dataset merge`, which gives the dataset a single `medirl dataset build` of the same
logs gives, byte for byte. The logs, the `medirl` binary and the parts' folder must be
reachable under the same paths from every worker (a shared file system), as with any
batch engine.

    python3 deploy/ray_dataset_build.py --parts 8 --out DATA -- --logs logs/*.mcap --seed 0

Everything after `--` is passed to every `medirl dataset build` unchanged (never --part,
--part-by or --out, which the driver sets). Without --address, Ray starts a local cluster
of --local-cpus workers; with --address auto, or ray://HOST:10001, the tasks go to a
running cluster. See docs/scale.md.
"""

import argparse
import os
import shutil
import subprocess
import sys
import tempfile

import ray


@ray.remote(num_cpus=1)
def build_part(medirl, build_args, index, count, part_by, part_dir):
    """One part, built by the medirl binary on whichever worker Ray chose."""
    command = [
        medirl, "dataset", "build", *build_args,
        "--part", f"{index}/{count}", "--part-by", part_by,
        "--out", part_dir, "--force",
    ]
    done = subprocess.run(command, capture_output=True, text=True)
    return index, done.returncode, done.stdout, done.stderr


class PartFailed(Exception):
    def __init__(self, index, count, code, stderr):
        super().__init__(f"part {index}/{count} failed (exit {code}): {stderr.strip()}")
        self.code = code


def run(medirl, build_args, out, parts, part_by="window", work=None, force=False,
        keep_parts=False):
    """Builds the parts as Ray tasks (Ray must be initialised) and merges them into `out`.

    Returns the merge's stdout. Raises PartFailed for the first part that failed, and
    subprocess.CalledProcessError when the merge is refused.
    """
    for flag in ("--part", "--part-by", "--out"):
        if flag in build_args:
            raise ValueError(f"{flag} is set by the driver; leave it out of the build flags")
    made_work = work is None
    if made_work:
        parent = os.path.dirname(os.path.abspath(out))
        os.makedirs(parent, exist_ok=True)
        work = tempfile.mkdtemp(prefix=os.path.basename(out) + ".parts-", dir=parent)
    part_dirs = [os.path.join(work, f"part-{i:04}-of-{parts:04}") for i in range(parts)]
    pending = [
        build_part.remote(medirl, list(build_args), i, parts, part_by, part_dirs[i])
        for i in range(parts)
    ]
    results = sorted(ray.get(pending))
    for index, code, _, stderr in results:
        if code != 0:
            raise PartFailed(index, parts, code, stderr)
    merge = [medirl, "dataset", "merge", *part_dirs, "--out", out]
    if force:
        merge.append("--force")
    merged = subprocess.run(merge, capture_output=True, text=True)
    if merged.returncode != 0:
        raise subprocess.CalledProcessError(merged.returncode, merge, merged.stdout,
                                            merged.stderr)
    if made_work and not keep_parts:
        shutil.rmtree(work, ignore_errors=True)
    return merged.stdout


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if "--" in argv:
        split = argv.index("--")
        ours, build_args = argv[:split], argv[split + 1:]
    else:
        ours, build_args = argv, []
    parser = argparse.ArgumentParser(
        description="Build a medirl dataset as Ray tasks (dataset build --part), then "
                    "merge the parts (dataset merge). Build flags go after `--`.")
    parser.add_argument("--parts", type=int, required=True, help="number of parts N")
    parser.add_argument("--part-by", choices=["window", "log"], default="window",
                        help="medirl dataset build --part-by")
    parser.add_argument("--out", required=True, help="the merged dataset's folder")
    parser.add_argument("--force", action="store_true",
                        help="replace a non-empty --out")
    parser.add_argument("--medirl", default=shutil.which("medirl") or "medirl",
                        help="the medirl binary, the same path on every worker")
    parser.add_argument("--work", help="folder for the parts (shared by every worker); "
                                       "default: a new sibling of --out, removed after "
                                       "the merge")
    parser.add_argument("--keep-parts", action="store_true",
                        help="keep the default parts folder after the merge")
    parser.add_argument("--address", help="a running Ray cluster (auto, ray://HOST:PORT); "
                                          "default: start a local one")
    parser.add_argument("--local-cpus", type=int, default=os.cpu_count(),
                        help="workers of the local cluster (without --address)")
    args = parser.parse_args(ours)
    if args.parts < 1:
        parser.error(f"--parts {args.parts}: needs at least 1")
    if not build_args:
        parser.error("no build flags: pass `-- --logs LOG ...` and any dataset build flags")
    if args.address:
        ray.init(address=args.address)
    else:
        ray.init(num_cpus=args.local_cpus, include_dashboard=False)
    try:
        print(run(args.medirl, build_args, args.out, args.parts, args.part_by, args.work,
                  args.force, args.keep_parts), end="")
    except PartFailed as e:
        print(f"ray_dataset_build: {e}", file=sys.stderr)
        return 2 if e.code == 2 else 1
    except subprocess.CalledProcessError as e:
        print(f"ray_dataset_build: the merge failed: {e.stderr.strip()}", file=sys.stderr)
        return 2 if e.returncode == 2 else 1
    except ValueError as e:
        print(f"ray_dataset_build: {e}", file=sys.stderr)
        return 2
    finally:
        ray.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
