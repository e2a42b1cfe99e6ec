"""bench/pack_wheels.sh with RESPLIT=1 cuts the xz tarball of the wheel parts already there again,
into parts of at most PART_BYTES, byte for byte the same tarball, each part with its stage.sh;
and it refuses clearly where there are no parts or they do not make one xz tarball.

The GPU machine's calls carry the working tree beside one part (docs/results.md, the runbook), so
a grown tree needs smaller parts; unpacking and recompressing the wheels takes minutes, this
seconds. The test runs the script in a scratch git repository with a small stand-in tarball."""

import lzma
import os
import shutil
import subprocess
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "bench" / "pack_wheels.sh"

pytestmark = pytest.mark.skipif(shutil.which("xz") is None or shutil.which("git") is None,
                                reason="needs xz and git")


def _repo(tmp_path: Path) -> Path:
    root = tmp_path / "repo"
    (root / "bench").mkdir(parents=True)
    shutil.copy(SCRIPT, root / "bench" / "pack_wheels.sh")
    subprocess.run(["git", "init", "-q", str(root)], check=True)
    return root


def _run(root: Path, **env) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", "bench/pack_wheels.sh"], cwd=root, capture_output=True,
                          text=True, env={**os.environ, **env}, timeout=120)


def _parts(root: Path) -> list[Path]:
    qs = sorted((root / ".devwheels").glob("q*"), key=lambda d: int(d.name[1:]))
    return [p for d in qs for p in sorted(d.glob("site.tar.xz.part*"))]


def test_resplit_cuts_the_same_tarball_into_smaller_parts(tmp_path):
    root = _repo(tmp_path)
    blob = lzma.compress(os.urandom(200_000), preset=0)   # random: xz keeps its size
    half = len(blob) // 2
    for k, chunk in ((1, blob[:half]), (2, blob[half:])):
        d = root / ".devwheels" / f"q{k}"
        d.mkdir(parents=True)
        (d / f"site.tar.xz.part{k - 1:02d}").write_bytes(chunk)

    r = _run(root, RESPLIT="1", PART_BYTES="60000")
    assert r.returncode == 0, r.stderr
    parts = _parts(root)
    n = -(-len(blob) // 60000)
    assert len(parts) == n and n >= 4
    assert all(p.stat().st_size <= 60000 for p in parts)
    assert b"".join(p.read_bytes() for p in parts) == blob
    assert [p.parent.name for p in parts] == [f"q{k}" for k in range(1, n + 1)]
    for k in range(1, n + 1):
        stage = (root / ".devwheels" / f"q{k}" / "stage.sh").read_text()
        assert f"if [[ $have -lt {n} ]]" in stage and f'echo "staged q{k} (' in stage
    assert f"{n} parts of <= 60000 bytes" in r.stdout


def test_resplit_without_parts_says_so(tmp_path):
    r = _run(_repo(tmp_path), RESPLIT="1")
    assert r.returncode == 2 and "RESPLIT=1: no .devwheels/q*/site.tar.xz.part*" in r.stderr


def test_resplit_of_parts_that_are_not_one_tarball_says_so(tmp_path):
    root = _repo(tmp_path)
    d = root / ".devwheels" / "q1"
    d.mkdir(parents=True)
    (d / "site.tar.xz.part00").write_bytes(b"not an xz stream")
    r = _run(root, RESPLIT="1")
    assert r.returncode == 2 and "do not make one xz tarball" in r.stderr
    assert (d / "site.tar.xz.part00").read_bytes() == b"not an xz stream"   # nothing removed
