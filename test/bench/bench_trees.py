"""The baselines the benchmarks measure beside this tree: an unpacked ``git archive`` of a commit."""
import os
import subprocess

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def checkout(commit: str) -> str:
    """An unpacked tree of ``commit`` under /tmp (made once; a partial one is never used)."""
    path = f"/tmp/tmd_bench_{commit}"
    if not os.path.isdir(path):
        os.makedirs(path + ".part", exist_ok=True)
        archive = subprocess.run(["git", "-C", ROOT, "archive", commit], check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", path + ".part"], input=archive, check=True)
        os.replace(path + ".part", path)
    return path
