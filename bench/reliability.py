"""Load, faults and hostile input against the real service (RELIABILITY.md's rows).

Each section starts its own service (uvicorn + workers, or the service in front of a real Dask
scheduler and workers) on 127.0.0.1 with a temporary data dir, drives it over HTTP and prints
one JSON line of figures; every check that fails is listed and makes the exit status 1.

    .venv/bin/python bench/reliability.py load [--backend local|dask] [--ops 500] [--concurrency 16]
    .venv/bin/python bench/reliability.py faults [--backend local|dask]
    .venv/bin/python bench/reliability.py hostile
    .venv/bin/python bench/reliability.py throughput    # 16 512² frames on 1, 2, 4 Dask
                                                        # workers: 16 jobs, then one batch
    .venv/bin/python bench/reliability.py all

The suite runs bounded versions of each (tests/service/test_reliability.py).
"""

from __future__ import annotations

import argparse
import base64
import concurrent.futures
import contextlib
import hashlib
import json
import os
import random
import signal
import statistics
import struct
import subprocess
import sys
import tempfile
import threading
import time
import zlib
from pathlib import Path

import httpx

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from tests.service.conftest import ServiceProcess  # noqa: E402
from tests.service.test_jobs import slow_body, worker_pids  # noqa: E402

PROBLEM = "application/problem+json"
CUBE = {
    "meshes": [{"type": "cube", "material": 0}],
    "materials": [{"color": [1.0, 0.0, 0.0, 1.0]}],
    "camera": {"eye": [0, 0, 3], "target": [0, 0, 0]},
}
SMALL = {"width": 64, "height": 64}


# ---------------------------------------------------------------- services
@contextlib.contextmanager
def service(backend: str, workers: int = 2, env: dict | None = None, data_dir: Path | None = None):
    """The service (and for ``dask`` a scheduler and ``workers`` workers) for the block."""
    with tempfile.TemporaryDirectory(prefix="reliability-") as tmp:
        root = Path(tmp)
        cluster = None
        extra = dict(env or {})
        if backend == "dask":
            from tests.service.dask_cluster import DaskCluster

            cluster = DaskCluster(root, workers=workers).start()
            extra |= {"RENDER_EXECUTOR": "dask", "RENDER_DASK_SCHEDULER": cluster.address}
        svc = ServiceProcess(data_dir or root / "data", env=extra, workers=workers)
        try:
            svc.start()
            svc.cluster = cluster
            yield svc
        finally:
            svc.stop()
            if cluster is not None:
                cluster.stop()


def tree_rss_kib(pid: int) -> int:
    """Resident memory of ``pid`` and its descendants (KiB)."""
    children: dict[int, list[int]] = {}
    rss: dict[int, int] = {}
    for stat in Path("/proc").glob("[0-9]*/status"):
        try:
            text = stat.read_text()
        except OSError:
            continue
        fields = dict(line.split(":", 1) for line in text.splitlines() if ":" in line)
        p, ppid = int(fields["Pid"]), int(fields["PPid"])
        children.setdefault(ppid, []).append(p)
        rss[p] = int(fields.get("VmRSS", "0 kB").split()[0])
    total, stack = 0, [pid]
    while stack:
        p = stack.pop()
        total += rss.get(p, 0)
        stack.extend(children.get(p, []))
    return total


class RssSampler(threading.Thread):
    def __init__(self, pids: list[int]):
        super().__init__(daemon=True)
        self.pids, self.peak, self.running = pids, 0, True

    def run(self) -> None:
        while self.running:
            self.peak = max(self.peak, sum(tree_rss_kib(p) for p in self.pids))
            time.sleep(0.1)


# ---------------------------------------------------------------- load
def _glb() -> bytes:
    from service.api.schemas import _triangle_gltf

    js = json.dumps(_triangle_gltf()).encode()
    js += b" " * (-len(js) % 4)
    return (
        struct.pack("<4sII", b"glTF", 2, 20 + len(js))
        + struct.pack("<II", len(js), 0x4E4F534A)
        + js
    )


def one_op(client: httpx.Client, kind: str) -> tuple[str, int, float, bool]:
    """One operation of the mix: (kind, final status, seconds, Retry-After present)."""
    started = time.monotonic()
    if kind == "render-json":
        r = client.post("/v1/render", json={"scene": CUBE, "settings": SMALL})
    elif kind == "render-glb":
        r = client.post(
            "/v1/render?width=64&height=64",
            content=_glb(),
            headers={"content-type": "model/gltf-binary"},
        )
    elif kind == "render-multipart":
        r = client.post(
            "/v1/render",
            files={"scene": ("s.json", json.dumps(CUBE))},
            data={"settings": json.dumps(SMALL)},
        )
    elif kind == "job":
        r = client.post("/v1/jobs", json={"scene": CUBE, "settings": SMALL})
        if r.status_code == 202:
            job_id = r.json()["id"]
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline:
                job = client.get(f"/v1/jobs/{job_id}")
                if job.status_code >= 500 or job.json()["status"] in ("succeeded", "failed"):
                    break
                time.sleep(0.05)
            if job.status_code < 500 and job.json()["status"] == "succeeded":
                r = client.get(f"/v1/jobs/{job_id}/outputs/color.png")
            else:
                r = job if job.status_code >= 500 else httpx.Response(599)
    elif kind == "list":
        r = client.get("/v1/jobs", params={"page_size": 20})
    elif kind == "bad":
        r = client.post("/v1/render", json={"scene": {"meshes": [{"type": "teapot"}]}})
    else:
        r = client.get("/metrics")
    return kind, r.status_code, time.monotonic() - started, "retry-after" in r.headers


MIX = ["render-json"] * 4 + ["render-glb"] * 2 + ["render-multipart"] * 2 + ["job"] * 3
MIX += ["list", "bad", "metrics"]


def load(backend: str = "local", ops: int = 500, concurrency: int = 16, seed: int = 10) -> dict:
    """``ops`` mixed operations at ``concurrency``: no 5xx, every 429 with Retry-After."""
    rng = random.Random(seed)
    plan = [rng.choice(MIX) for _ in range(ops)]
    with service(backend, env={"RENDER_QUEUE_LENGTH": "8"}) as svc:
        pids = [svc.proc.pid] + [p.pid for p in (svc.cluster.worker_procs if svc.cluster else [])]
        sampler = RssSampler(pids)
        sampler.start()
        started = time.monotonic()
        with httpx.Client(base_url=svc.url, timeout=180) as client:
            with concurrent.futures.ThreadPoolExecutor(concurrency) as pool:
                results = list(pool.map(lambda k: one_op(client, k), plan))
            healthy = client.get("/readyz").status_code == 200
            waits = queue_waits(client.get("/metrics").text)
        wall = time.monotonic() - started
        sampler.running = False
        sampler.join()
    statuses: dict[str, int] = {}
    for _, status, _, _ in results:
        statuses[str(status)] = statuses.get(str(status), 0) + 1
    latencies = sorted(s for _, status, s, _ in results if status < 400)
    too_many = [r for r in results if r[1] == 429]
    fives = [r for r in results if r[1] >= 500]
    figures = {
        "section": "load",
        "backend": backend,
        "ops": ops,
        "concurrency": concurrency,
        "statuses": statuses,
        "p50_ms": round(statistics.median(latencies) * 1000, 1) if latencies else None,
        "p99_ms": round(latencies[int(len(latencies) * 0.99) - 1] * 1000, 1) if latencies else None,
        "wall_s": round(wall, 1),
        "rss_peak_mib": round(sampler.peak / 1024, 1),
        "queue_wait": waits,
        "failures": [],
    }
    if fives:
        figures["failures"].append(f"{len(fives)} 5xx: {fives[:5]}")
    if any(not r[3] for r in too_many):
        figures["failures"].append("a 429 without Retry-After")
    if not healthy:
        figures["failures"].append("not ready after the load")
    return figures


def queue_waits(metrics: str) -> dict:
    """Per kind, from ``render_queue_wait_seconds``: count, mean and the bucket bound under
    which 99 % of the waits fall (ms)."""
    buckets: dict[str, list[tuple[float, float]]] = {}
    sums: dict[str, float] = {}
    counts: dict[str, float] = {}
    for line in metrics.splitlines():
        if not line.startswith("render_queue_wait_seconds"):
            continue
        name, value = line.rsplit(" ", 1)
        kind = name.split('kind="', 1)[1].split('"', 1)[0]
        if name.startswith("render_queue_wait_seconds_bucket"):
            bound = name.split('le="', 1)[1].split('"', 1)[0]
            buckets.setdefault(kind, []).append((float(bound), float(value)))
        elif name.startswith("render_queue_wait_seconds_sum"):
            sums[kind] = float(value)
        elif name.startswith("render_queue_wait_seconds_count"):
            counts[kind] = float(value)
    out = {}
    for kind, count in counts.items():
        if not count:
            continue
        p99 = next(b for b, c in sorted(buckets[kind]) if c >= 0.99 * count)
        out[kind] = {
            "count": int(count),
            "mean_ms": round(sums[kind] / count * 1000, 1),
            "p99_under_ms": p99 * 1000 if p99 != float("inf") else None,
        }
    return out


# ---------------------------------------------------------------- faults
def _wait(client: httpx.Client, job_id: str, timeout: float = 180) -> dict:
    deadline = time.monotonic() + timeout
    job: dict = {}
    while time.monotonic() < deadline:
        with contextlib.suppress(httpx.HTTPError):
            job = client.get(f"/v1/jobs/{job_id}").json()
            if job["status"] in ("succeeded", "failed", "cancelled"):
                return job
        time.sleep(0.1)
    return job


def _checksums(client: httpx.Client, jobs: list[str]) -> dict[str, str]:
    out = {}
    for job_id in jobs:
        r = client.get(f"/v1/jobs/{job_id}/outputs/color.png")
        out[job_id] = hashlib.sha256(r.content).hexdigest() if r.status_code == 200 else ""
    return out


def faults(backend: str = "local") -> dict:
    """SIGKILL a worker, the API process (and the scheduler on Dask) with jobs accepted: every
    job ends succeeded, earlier outputs keep their checksums; then the disk faults."""
    figures: dict = {"section": "faults", "backend": backend, "failures": [], "rows": {}}
    with service(backend) as svc:
        with httpx.Client(base_url=svc.url, timeout=60) as c:
            done = [c.post("/v1/jobs", json={"scene": CUBE, "settings": SMALL}).json()["id"]]
            done = [j for j in done if _wait(c, j)["status"] == "succeeded"]
            before = _checksums(c, done)
            # a worker SIGKILLed mid-render
            slow = c.post("/v1/jobs", json=slow_body(1024)).json()["id"]
            while c.get(f"/v1/jobs/{slow}").json()["status"] != "running":
                time.sleep(0.05)
            time.sleep(1.0)
            if backend == "dask":
                victim = svc.cluster.live_workers()[0]
                victim.kill()
                svc.cluster.start_worker()
            else:
                os.kill(worker_pids(svc.proc.pid)[0], signal.SIGKILL)
            end = _wait(c, slow)
            figures["rows"]["worker SIGKILL"] = end["status"]
            if end["status"] != "succeeded":
                figures["failures"].append(f"worker kill: the job {end['status']}")
            # the API process SIGKILLed with jobs accepted
            accepted = [c.post("/v1/jobs", json=slow_body(256)).json()["id"] for _ in range(3)]
            time.sleep(0.5)
        svc.stop(signal.SIGKILL)
        svc.start()
        with httpx.Client(base_url=svc.url, timeout=60) as c:
            ends = [_wait(c, j)["status"] for j in accepted]
            figures["rows"]["API SIGKILL"] = ends
            if ends != ["succeeded"] * 3:
                figures["failures"].append(f"API kill: {ends}")
            if backend == "dask":
                queued = [c.post("/v1/jobs", json=slow_body(256)).json()["id"] for _ in range(3)]
                time.sleep(0.5)
                svc.cluster.kill_scheduler()
                time.sleep(1)
                svc.cluster.start_scheduler()
                svc.cluster.start_worker()
                svc.cluster.start_worker()
                ends = [_wait(c, j)["status"] for j in queued]
                figures["rows"]["scheduler SIGKILL"] = ends
                if ends != ["succeeded"] * 3:
                    figures["failures"].append(f"scheduler kill: {ends}")
            after = _checksums(c, done)
            figures["rows"]["outputs intact"] = after == before
            if after != before:
                figures["failures"].append("an output changed")
    if backend == "local":
        figures["rows"] |= disk_faults(figures["failures"])
    return figures


def disk_faults(failures: list[str]) -> dict:
    """A 24 MiB tmpfs data dir filled while a job renders; a read-only one at start."""
    rows: dict = {}
    mnt = Path(tempfile.mkdtemp(prefix="reliability-disk-")) / "mnt"
    mnt.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=24m", "tmpfs", str(mnt)])
    if mounted.returncode != 0:
        rows["disk full"] = "skipped: cannot mount a tmpfs"
        return rows
    try:
        svc = ServiceProcess(mnt / "data", workers=1).start()
        try:
            with httpx.Client(base_url=svc.url, timeout=60) as c:
                job = c.post("/v1/jobs", json=slow_body(1024)).json()["id"]
                while c.get(f"/v1/jobs/{job}").json()["status"] != "running":
                    time.sleep(0.05)
                from tests.service.test_disk import fill

                filler = fill(mnt)
                refused = c.post("/v1/jobs", json={"scene": CUBE})
                ok = refused.status_code == 503 and "retry-after" in refused.headers
                from tests.service.test_disk import met_full_disk

                met_full_disk(c, job)
                filler.unlink()
                end = _wait(c, job)
                rows["disk full"] = {"submission": refused.status_code, "job": end["status"]}
                if not ok or end["status"] not in ("failed", "succeeded"):
                    failures.append(f"disk full: {rows['disk full']}")
        finally:
            svc.stop()
    finally:
        subprocess.run(["umount", "-l", str(mnt)])
    ro_mnt = mnt.parent / "ro"
    ro_mnt.mkdir()
    subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m,ro", "tmpfs", str(ro_mnt)], check=True)
    try:
        ro = ServiceProcess(ro_mnt, workers=1)
        try:
            ro.start(timeout=60)
            failures.append("a read-only data dir started")
        except RuntimeError as exc:
            rows["read-only data dir"] = "read-only" in str(exc)
            if "read-only" not in str(exc):
                failures.append("the read-only start did not say so")
        finally:
            ro.stop()
    finally:
        subprocess.run(["umount", "-l", str(ro_mnt)])
    return rows


# ---------------------------------------------------------------- hostile input
def _png_header(width: int, height: int) -> bytes:
    def chunk(kind: bytes, data: bytes) -> bytes:
        crc = zlib.crc32(kind + data) & 0xFFFFFFFF
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", crc)

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    idat = chunk(b"IDAT", zlib.compress(b"\0" * 16))
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + idat + chunk(b"IEND", b"")


def _gltf_with(**changes) -> dict:
    from service.api.schemas import _triangle_gltf

    doc = _triangle_gltf()
    doc.update(changes)
    return doc


def hostile_requests() -> list[tuple[str, str, str, dict]]:
    """(name, method, path, httpx kwargs): each must be a 4xx problem+json."""
    J = {"content-type": "application/json"}
    cases: list[tuple[str, str, str, dict]] = []

    def add(name: str, method: str = "POST", path: str = "/v1/render", **kwargs) -> None:
        cases.append((name, method, path, kwargs))

    deep = "[" * 600 + "]" * 600
    for path in ("/v1/render", "/v1/jobs"):
        add(
            f"deep-native{path}", path=path, content=f'{{"scene": {{"meshes": {deep}}}}}', headers=J
        )
        add(
            f"deep-settings{path}",
            path=path,
            content=f'{{"scene": {{}}, "settings": {deep}}}',
            headers=J,
        )
        add(
            f"deep-gltf{path}",
            path=path,
            json={"scene": {"gltf": _gltf_with(extras=json.loads(deep))}},
        )
        add(f"deep-brackets{path}", path=path, content=b"[" * 100000, headers=J)
    # encodings
    add("lone-surrogate-key", content=b'{"\\ud800": 1, "scene": {}}', headers=J)
    add("lone-surrogate-value", content=b'{"scene": {"meshes": [{"type": "\\udfff"}]}}', headers=J)
    add("invalid-utf8", content=b'{"scene": "\xff\xfe"}', headers=J)
    add("utf16-body", content='{"scene": {}}'.encode("utf-16"), headers=J)
    add("nul-bytes", content=b'{"scene": {}}\x00\x00', headers=J)
    add("bom-json", content=b"\xef\xbb\xbf{", headers=J)
    add("truncated-json", content=b'{"scene": {"meshes": [', headers=J)
    add("json-array", json=[1, 2, 3])
    add("json-number", content=b"1e999999", headers=J)
    add("json-nan", content=b'{"scene": {"meshes": [{"type": "cube", "size": NaN}]}}', headers=J)
    add("json-infinity", content=b'{"scene": {}, "settings": {"width": Infinity}}', headers=J)
    add(
        "huge-number",
        content=b'{"scene": {}, "settings": {"width": 1' + b"0" * 5000 + b"}}",
        headers=J,
    )
    add("no-content-type", content=b"{}")
    add("wrong-content-type", content=b"{}", headers={"content-type": "text/plain"})
    add("empty-body", content=b"", headers=J)
    add("empty-glb-body", content=b"", headers={"content-type": "model/gltf-binary"})
    add("junk-errors", json={"scene": {**CUBE, "materials": [{"color": "x", "y": 1}] * 5000}})
    add("junk-settings", json={"scene": CUBE, "settings": {f"k{i}": i for i in range(5000)}})
    # limits and bombs
    for name, settings in {
        "width-over": {"width": 100000},
        "height-over": {"height": 100000},
        "pixels-over": {"width": 8192, "height": 8192},
        "samples-over": {"samples": 64},
        "samples-not-square": {"samples": 3},
        "width-zero": {"width": 0},
        "width-negative": {"width": -5},
        "width-string": {"width": "512"},
        "width-float": {"width": 512.5},
        "bad-shading": {"shading": "raytraced"},
        "bad-format": {"format": "gif"},
        "bad-output": {"outputs": ["../../etc/passwd"]},
        "camera-nan": {"camera": {"eye": [0, 0, "nan"], "target": [0, 0, 0]}},
        "camera-degenerate": {"camera": {"eye": [0, 0, 0], "target": [0, 0, 0]}},
        "ambient-long": {"ambient": [0.1] * 1000},
        "env-bomb": {
            "environment": {"image": base64.b64encode(_png_header(100000, 100000)).decode()}
        },
        "env-not-base64": {"environment": {"image": "%%%"}},
        "env-not-image": {"environment": {"image": base64.b64encode(b"hello").decode()}},
        "env-truncated-png": {
            "environment": {"image": base64.b64encode(_png_header(64, 64)[:30]).decode()}
        },
        "background-env-none": {"background": "environment", "environment": "none"},
    }.items():
        add(name, json={"scene": CUBE, "settings": settings})
    for name, scene in {
        "triangles-over": {"meshes": [{"type": "sphere", "segments": 8192, "rings": 8192}]},
        "unknown-primitive": {"meshes": [{"type": "teapot"}]},
        "material-missing": {"meshes": [{"type": "cube", "material": 9}]},
        "indices-out-of-range": {
            "meshes": [{"type": "mesh", "positions": [[0, 0, 0]] * 3, "indices": [[0, 1, 7]]}]
        },
        "positions-nan": {
            "meshes": [{"type": "mesh", "positions": [[0, 0, "x"]] * 3, "indices": [[0, 1, 2]]}]
        },
        "zero-quaternion": {"meshes": [{"type": "cube", "rotation": [0, 0, 0, 0]}]},
        "scene-string": "cube",
        "scene-list": [CUBE],
        "gltf-and-glb": {"gltf": {}, "glb": ""},
        "gltf-not-object": {"gltf": "x"},
        "glb-not-base64": {"glb": "!!!"},
        "glb-wrong-magic": {"glb": base64.b64encode(b"GLTF" + _glb()[4:]).decode()},
        "gltf-no-asset": {"gltf": {"scenes": []}},
        "gltf-version-1": {"gltf": _gltf_with(asset={"version": "1.0"})},
    }.items():
        add(name, json={"scene": scene})
    # URIs that point outside the upload or to the network
    for name, uri in {
        "uri-file": "file:///etc/passwd",
        "uri-absolute": "/etc/passwd",
        "uri-parent": "../../../etc/passwd",
        "uri-http": "http://127.0.0.1:1/x.bin",
        "uri-https": "https://example.invalid/x.bin",
        "uri-ftp": "ftp://127.0.0.1/x",
        "uri-data-bad": "data:application/octet-stream;base64,%%%",
        "uri-data-short": "data:application/octet-stream;base64,AAAA",
        "uri-encoded-parent": "..%2F..%2Fetc%2Fpasswd",
        "uri-unc": "\\\\server\\share\\x.bin",
    }.items():
        doc = _gltf_with()
        doc["buffers"][0]["uri"] = uri
        add(name, json={"scene": {"gltf": doc}})
        if name in ("uri-parent", "uri-absolute", "uri-encoded-parent"):
            add(f"{name}-multipart", files={"scene": ("s.gltf", json.dumps(doc))})
    # truncated and corrupted GLBs
    glb = _glb()
    for cut in (0, 3, 4, 11, 12, 19, 20, 27, 40, len(glb) // 2, len(glb) - 1):
        add(
            f"glb-truncated-{cut}",
            content=glb[:cut] or b"\0",
            headers={"content-type": "model/gltf-binary"},
        )
    for offset in (0, 4, 8, 12, 16):
        broken = bytearray(glb)
        broken[offset : offset + 4] = b"\xff\xff\xff\xff"
        add(
            f"glb-corrupt-{offset}",
            content=bytes(broken),
            headers={"content-type": "model/gltf-binary"},
        )
    add(
        "glb-json-garbage",
        content=glb[:20] + b"\xff" * (len(glb) - 20),
        headers={"content-type": "model/gltf-binary"},
    )
    # multipart abuse
    add("multipart-no-scene", files={"assets": ("a.bin", b"x")})
    add("multipart-two-scenes", files=[("scene", ("a.json", b"{}")), ("scene", ("b.json", b"{}"))])
    add(
        "multipart-unknown-part", files={"scene": ("a.json", json.dumps(CUBE)), "evil": ("x", b"x")}
    )
    add("multipart-empty-scene", files={"scene": ("a.json", b"")})
    add(
        "multipart-bad-settings",
        files={"scene": ("a.json", json.dumps(CUBE))},
        data={"settings": "{"},
    )
    add(
        "multipart-garbage",
        content=b"--x\r\n\r\n",
        headers={"content-type": "multipart/form-data; boundary=x"},
    )
    add("multipart-no-boundary", content=b"abc", headers={"content-type": "multipart/form-data"})
    add(
        "query-unknown",
        path="/v1/render?evil=1",
        content=glb,
        headers={"content-type": "model/gltf-binary"},
    )
    add(
        "query-width-text",
        path="/v1/render?width=abc",
        content=glb,
        headers={"content-type": "model/gltf-binary"},
    )
    add("query-with-json", path="/v1/render?width=64", json={"scene": CUBE})
    # jobs and paths
    add("job-unknown", method="GET", path="/v1/jobs/" + "0" * 32)
    add("job-bad-id", method="GET", path="/v1/jobs/..%2F..%2Fetc")
    add(
        "job-output-traversal",
        method="GET",
        path="/v1/jobs/" + "0" * 32 + "/outputs/..%2Fjobs.sqlite3",
    )
    add("job-list-bad-token", method="GET", path="/v1/jobs?page_token=!!!")
    add("job-list-bad-size", method="GET", path="/v1/jobs?page_size=-1")
    add(
        "idempotency-key-bad",
        path="/v1/jobs",
        json={"scene": CUBE},
        headers={"Idempotency-Key": "a b"},
    )
    add("method-put", method="PUT", path="/v1/render")
    add("unknown-path", method="GET", path="/v1/../../etc/passwd")
    return cases


AUTH_CASES: list[tuple[str, dict]] = [
    ("no-authorization", {}),
    ("bare-bearer", {"authorization": "Bearer"}),
    ("wrong-key", {"authorization": "Bearer not-the-key"}),
    ("key-prefix", {"authorization": "Bearer s3cret-key-"}),
    ("key-with-suffix", {"authorization": "Bearer s3cret-key-1x"}),
    ("basic-scheme", {"authorization": "Basic " + base64.b64encode(b"a:s3cret-key-1").decode()}),
    ("token-scheme", {"authorization": "Token s3cret-key-1"}),
    ("name-as-key", {"authorization": "Bearer alice"}),
    ("name-colon-key", {"authorization": "Bearer alice:s3cret-key-1"}),
    ("x-api-key-header", {"x-api-key": "s3cret-key-1"}),
]


def hostile(limit_s: float = 10.0) -> dict:
    """Every hostile request a 4xx problem+json within ``limit_s``; healthy after."""
    cases = hostile_requests()
    failures, slowest = [], 0.0
    statuses: dict[str, int] = {}
    env = {"RENDER_API_KEYS": "alice:s3cret-key-1", "RENDER_BODY_TIMEOUT_SECONDS": "5"}
    with service("local", env=env) as svc:
        auth = {"authorization": "Bearer s3cret-key-1"}
        with httpx.Client(base_url=svc.url, timeout=limit_s + 5) as c:
            all_cases = [
                (n, m, p, {**k, "headers": {**auth, **k.get("headers", {})}})
                for n, m, p, k in cases
            ]
            for name, headers in AUTH_CASES:
                all_cases.append(
                    (
                        f"auth-{name}",
                        "POST",
                        "/v1/render",
                        {"json": {"scene": CUBE}, "headers": headers},
                    )
                )
                all_cases.append((f"auth-{name}-jobs", "GET", "/v1/jobs", {"headers": headers}))
            all_cases.append(("auth-query-token", "GET", "/v1/jobs?access_token=s3cret-key-1", {}))
            for name, method, path, kwargs in all_cases:
                started = time.monotonic()
                try:
                    r = c.request(method, path, **kwargs)
                except httpx.HTTPError as exc:
                    failures.append(f"{name}: {type(exc).__name__}")
                    continue
                elapsed = time.monotonic() - started
                slowest = max(slowest, elapsed)
                statuses[str(r.status_code)] = statuses.get(str(r.status_code), 0) + 1
                ok = 400 <= r.status_code < 500 and r.headers.get("content-type", "").startswith(
                    PROBLEM
                )
                if ok:
                    problem = r.json()
                    ok = problem.get("status") == r.status_code and "type" in problem
                if not ok or elapsed > limit_s:
                    failures.append(f"{name}: {r.status_code} in {elapsed:.2f} s {r.text[:120]!r}")
            healthy = (
                c.get("/healthz").status_code == 200
                and c.get("/readyz").status_code == 200
                and c.post(
                    "/v1/render", json={"scene": CUBE, "settings": SMALL}, headers=auth
                ).status_code
                == 200
            )
            metrics = c.get("/metrics").text
    if not healthy:
        failures.append("not healthy after the hostile requests")
    if 'status="500"' in metrics:
        failures.append("a 500 in /metrics")
    return {
        "section": "hostile",
        "requests": len(all_cases),
        "distinct": len({name for name, *_ in all_cases}),
        "statuses": statuses,
        "slowest_s": round(slowest, 2),
        "healthy_after": healthy,
        "failures": failures,
    }


# ---------------------------------------------------------------- throughput
FRAME = {
    "scene": {
        "meshes": [{"type": "sphere", "segments": 256, "rings": 128}],
        "lights": [{"type": "point", "position": [2, 2, 2], "intensity": 8}],
        "camera": {"eye": [0, 0, 3], "target": [0, 0, 0]},
    },
    "settings": {"width": 512, "height": 512, "samples": 4, "outputs": ["color.png"]},
}


def throughput(workers: int, frames: int = 16) -> dict:
    """Frames/s of ``frames`` 512² frames on ``workers`` Dask workers of one kernel thread
    each, two ways on the same service: ``frames`` one-frame jobs, and one batch job of
    ``frames`` turntable frames (each frame a task, as many at once as there are workers)."""
    env = {"RENDER_QUEUE_LENGTH": str(frames)}
    batch = {**FRAME, "settings": {**FRAME["settings"], "turntable": {"frames": frames}}}
    with service("dask", workers=workers, env=env) as svc, svc.client(timeout=120) as c:
        c.post("/v1/render", json={"scene": CUBE, "settings": SMALL})  # warm
        started = time.monotonic()
        ids = [c.post("/v1/jobs", json=FRAME).json()["id"] for _ in range(frames)]
        ends = [_wait(c, job_id, timeout=600)["status"] for job_id in ids]
        jobs_wall = time.monotonic() - started
        started = time.monotonic()
        batch_job = _wait(c, c.post("/v1/jobs", json=batch).json()["id"], timeout=600)
        batch_wall = time.monotonic() - started
    failures = [] if ends == ["succeeded"] * frames else [f"jobs: {ends}"]
    if batch_job["status"] != "succeeded" or batch_job["frames_done"] != frames:
        failures.append(f"batch: {batch_job['status']}, {batch_job['frames_done']} frames")
    return {
        "section": "throughput",
        "backend": "dask",
        "workers": workers,
        "frames": frames,
        "frames_per_s": round(frames / jobs_wall, 2),
        "wall_s": round(jobs_wall, 1),
        "batch_frames_per_s": round(frames / batch_wall, 2),
        "batch_wall_s": round(batch_wall, 1),
        "failures": failures,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("section", choices=["load", "faults", "hostile", "throughput", "all"])
    parser.add_argument("--backend", choices=["local", "dask"], default="local")
    parser.add_argument("--ops", type=int, default=500)
    parser.add_argument("--concurrency", type=int, default=16)
    args = parser.parse_args()
    runs = []
    if args.section in ("load", "all"):
        backends = ["local", "dask"] if args.section == "all" else [args.backend]
        runs += [load(b, args.ops, args.concurrency) for b in backends]
    if args.section in ("faults", "all"):
        backends = ["local", "dask"] if args.section == "all" else [args.backend]
        runs += [faults(b) for b in backends]
    if args.section in ("hostile", "all"):
        runs.append(hostile())
    if args.section in ("throughput", "all"):
        runs += [throughput(w) for w in (1, 2, 4)]
    for run in runs:
        print(json.dumps(run))
    return 1 if any(run["failures"] for run in runs) else 0


if __name__ == "__main__":
    sys.exit(main())
