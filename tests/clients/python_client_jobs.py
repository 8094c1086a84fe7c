"""A lab's integration through the Python client generated from openapi.yaml.

Run by tests/api/clients.rs as `python python_client_jobs.py BASE_URL` with the generated
package `avrecon_client` on PYTHONPATH. For the first sonar and the first room example the
service lists, it downloads the capture files, uploads them as a multipart job, follows the
job's events to the end, reads the typed result, checks it against the example's truth.json,
and downloads the model and every artifact. Prints one line per job; exits non-zero (an
assertion) on the first thing that does not hold.
"""

import hashlib
import io
import json
import math
import sys

import httpx

from avrecon_client import Client
from avrecon_client.api.examples import get_example_file, list_examples
from avrecon_client.api.jobs import create_job, get_job, job_events
from avrecon_client.api.outputs import get_artifact, get_model, get_result, list_artifacts
from avrecon_client.models import (
    Artifact,
    CreateJobBody,
    Example,
    Job,
    JobStatus,
    RoomManifest,
    RoomResult,
    Side,
    SonarManifest,
    SonarResult,
)
from avrecon_client.types import File

# How far a reconstruction may be from the truth here: loose bounds that only a broken
# integration misses (the API tests hold the service to much tighter ones).
ROOM_BOUNDARY_TOLERANCE_M = 0.05
SONAR_POINT_TOLERANCE_M = 0.010


def download(client: Client, example: Example, name: str) -> bytes:
    got = get_example_file.sync(example.name, name, client=client)
    assert isinstance(got, File), f"{example.name}/{name}: {got!r}"
    return got.payload.read()


def capture(client: Client, example: Example):
    """The example's manifest (JSON), its upload parts `(part, File)` and its truth."""
    manifest, parts, truth = None, [], None
    for f in example.files:
        data = download(client, example, f.name)
        assert len(data) == f.bytes_, f"{f.name}: {len(data)} bytes, listed {f.bytes_}"
        if f.name == "truth.json":
            truth = json.loads(data)
        elif f.part == "manifest":
            manifest = json.loads(data)
        elif isinstance(f.part, str):
            parts.append((f.part, File(payload=io.BytesIO(data), file_name=f.name, mime_type=f.media_type)))
    assert manifest is not None and truth is not None, f"{example.name}: no manifest or truth"
    return manifest, parts, truth


def events(text: str) -> list[Job]:
    """The Job of every `event: job` of a finished event stream."""
    jobs = []
    for block in text.replace("\r\n", "\n").split("\n\n"):
        lines = [line for line in block.split("\n") if line and not line.startswith(":")]
        fields = [line.split(":", 1) for line in lines]
        names = {k for k, _ in fields}
        data = "\n".join(v.removeprefix(" ") for k, v in fields if k == "data")
        if data:
            assert names >= {"event", "data"}, block
            jobs.append(Job.from_dict(json.loads(data)))
    return jobs


def run(client: Client, body: CreateJobBody) -> tuple[Job, object]:
    """Submit, follow the events until the stream closes, and fetch the result."""
    job = create_job.sync(client=client, body=body)
    assert isinstance(job, Job), f"not accepted: {job!r}"
    assert job.status in (JobStatus.QUEUED, JobStatus.RUNNING, JobStatus.SUCCEEDED), job
    stream = job_events.sync(job.id, client=client)
    assert isinstance(stream, str), f"events: {stream!r}"
    snapshots = events(stream)
    assert snapshots, f"no event for job {job.id}"
    last = snapshots[-1]
    assert last.status == JobStatus.SUCCEEDED, f"job {job.id} ended {last.status}: {last.error}"
    progress = [s.progress for s in snapshots]
    assert progress == sorted(progress), f"progress went back: {progress}"
    again = get_job.sync(job.id, client=client)
    assert isinstance(again, Job) and again.status == JobStatus.SUCCEEDED, again
    result = get_result.sync(job.id, client=client)
    return again, result


def outputs(client: Client, job: Job) -> int:
    """Download the model and every artifact; returns the model's size."""
    model = get_model.sync(job.id, client=client)
    assert isinstance(model, File), f"model: {model!r}"
    glb = model.payload.read()
    assert glb[:4] == b"glTF" and int.from_bytes(glb[8:12], "little") == len(glb), "not a .glb"
    artifacts = list_artifacts.sync(job.id, client=client)
    assert isinstance(artifacts, list) and artifacts, f"artifacts: {artifacts!r}"
    for a in artifacts:
        assert isinstance(a, Artifact), a
        got = get_artifact.sync(job.id, a.name, client=client)
        assert isinstance(got, File), f"{a.name}: {got!r}"
        data = got.payload.read()
        assert len(data) == a.bytes_ and hashlib.sha256(data).hexdigest() == a.sha256, a.name
    names = {a.name for a in artifacts}
    assert {"result.json", "model.glb"} <= names, names
    return len(glb)


def sonar_job(client: Client, example: Example) -> None:
    manifest, parts, truth = capture(client, example)
    frames = [f for part, f in parts if part == "frame"]
    body = CreateJobBody(manifest=SonarManifest.from_dict(manifest), frame=frames)
    job, result = run(client, body)
    assert isinstance(result, SonarResult), f"not a SonarResult: {type(result)}"
    assert result.points and len(result.points) == len(result.correspondences), result.points
    # Each true point (truth.json) has a reconstructed point near it.
    for t in truth["points_m"]:
        nearest = min(math.dist(t, p.position_m) for p in result.points)
        assert nearest <= SONAR_POINT_TOLERANCE_M, f"truth {t}: nearest point {nearest:.4f} m"
    size = outputs(client, job)
    print(f"sonar {example.name}: job {job.id}, {len(result.points)} points, model {size} bytes")


def room_job(client: Client, example: Example) -> None:
    manifest, parts, truth = capture(client, example)
    files = {"rir": [], "top": [], "bottom": []}
    for part, f in parts:
        files[part].append(f)
    body = CreateJobBody(
        manifest=RoomManifest.from_dict(manifest),
        rir=files["rir"],
        **{k: v[0] for k, v in files.items() if k != "rir" and v},
    )
    job, result = run(client, body)
    assert isinstance(result, RoomResult), f"not a RoomResult: {type(result)}"
    assert result.schema_version == 2, result.schema_version
    sides = [b.side for b in result.room.boundaries]
    assert len(set(sides)) == len(sides), f"a side twice: {sides}"
    assert sides == [s for s in Side if s in sides], f"not in -x, +x, … order: {sides}"
    # Each listed boundary lies where truth.json's room has that side.
    room = truth["room"]
    for b in result.room.boundaries:
        axis = "xyz".index(b.side.value[1])
        want = room["min_m" if b.side.value[0] == "-" else "max_m"][axis]
        assert abs(b.offset_m - want) <= ROOM_BOUNDARY_TOLERANCE_M, f"{b.side.value}: {b.offset_m} vs {want}"
        assert 0.0 <= b.confidence <= 1.0, b
    size = outputs(client, job)
    print(f"room {example.name}: job {job.id}, sides {[s.value for s in sides]}, model {size} bytes")


def main() -> None:
    base = sys.argv[1]
    client = Client(base_url=base, timeout=httpx.Timeout(300.0), raise_on_unexpected_status=True)
    examples = list_examples.sync(client=client)
    assert isinstance(examples, list), f"examples: {examples!r}"
    by_kind = {}
    for e in examples:
        by_kind.setdefault(e.kind, e)
    assert {"sonar", "room"} <= by_kind.keys(), by_kind.keys()
    sonar_job(client, by_kind["sonar"])
    room_job(client, by_kind["room"])


if __name__ == "__main__":
    main()
