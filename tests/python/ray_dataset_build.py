"""The Ray driver (deploy/ray_dataset_build.py) on a local Ray cluster of 2 workers,
against the direct `medirl dataset build`: the merged dataset must be byte-identical.

    python3 tests/python/ray_dataset_build.py MEDIRL WORKDIR LOG...

Run by tests/cli_ray.rs; prints one JSON line of what it compared.
"""

import importlib.util
import json
import os
import subprocess
import sys

import ray

HERE = os.path.dirname(os.path.abspath(__file__))
DRIVER = os.path.join(HERE, "..", "..", "deploy", "ray_dataset_build.py")
FILES = ("train.shard", "test.shard", "manifest.json")


def main():
    medirl, work, logs = sys.argv[1], sys.argv[2], sys.argv[3:]
    spec = importlib.util.spec_from_file_location("ray_dataset_build", DRIVER)
    driver = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(driver)
    build_args = ["--logs", *logs, "--spacing", "1", "--demo-length", "4",
                  "--min-demo-length", "2"]
    direct = os.path.join(work, "direct")
    subprocess.run([medirl, "dataset", "build", *build_args, "--out", direct],
                   check=True, capture_output=True)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        compared = {}
        for parts, by in ((3, "window"), (2, "log")):
            out = os.path.join(work, f"ray-{by}-{parts}")
            said = driver.run(medirl, build_args, out, parts, by)
            assert f"merged from {parts} parts" in said, said
            workers = set(ray.get([where.remote() for _ in range(8)]))
            for name in FILES:
                with open(os.path.join(direct, name), "rb") as a, \
                        open(os.path.join(out, name), "rb") as b:
                    assert a.read() == b.read(), f"{by} {parts}: {name} differs"
            leftover = [e for e in os.listdir(work) if ".parts-" in e]
            assert not leftover, f"parts folder left behind: {leftover}"
            compared[f"{by}-{parts}"] = list(FILES)
        # A bad build flag fails the part, and the driver names it.
        try:
            driver.run(medirl, [*build_args, "--spacing", "-1"],
                       os.path.join(work, "bad"), 2)
            raise AssertionError("a failing part was not reported")
        except driver.PartFailed as e:
            assert e.code == 2 and "--spacing" in str(e), str(e)
        print(json.dumps({"identical": compared, "ray": ray.__version__,
                          "worker_processes": len(workers)}))
    finally:
        ray.shutdown()


@ray.remote(num_cpus=1)
def where():
    return os.getpid()


if __name__ == "__main__":
    main()
