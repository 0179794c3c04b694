"""Paths the api builds stay inside the run folder, and tokens are never cached: checkpoint downloads
refuse symbolic links and anything outside the run folder, run ids `.` and `..` are refused
wherever an id is taken, and a response carrying a token says `Cache-Control: no-store`."""

from __future__ import annotations

import os
from pathlib import Path

import httpx
import pytest
from steady_actor.register import RegistrationError, validate_argv
from steady_actor.register import register as register_worker

from .conftest import ApiServer, make_run


@pytest.fixture(scope="module")
def api(shared_api: ApiServer) -> ApiServer:
    return shared_api


def _locs(response: httpx.Response) -> list[str]:
    assert response.status_code == 422, response.text
    return [".".join(str(part) for part in entry["loc"]) for entry in response.json()["detail"]]


def test_checkpoint_download_refuses_links_and_paths_outside_the_run(
    api: ApiServer, admin: httpx.Client, tmp_path: Path
) -> None:
    run = make_run(admin, name="links")
    folder = api.runs_dir / run["id"] / "checkpoint"
    folder.mkdir(parents=True)
    (folder / "model.zip").write_bytes(b"PK real checkpoint")
    secret = tmp_path / "secret.zip"
    secret.write_bytes(b"outside the run folder")
    (folder / "leak.zip").symlink_to(secret)
    (folder / "db.zip").symlink_to(api.db_path)
    os.link(secret, folder / "hard.zip")  # a hard link: a regular file inside, the data outside
    base = f"/api/v1/runs/{run['id']}/checkpoints"

    assert [c["name"] for c in admin.get(base).json()] == ["model.zip"]
    served = admin.get(f"{base}/model.zip")
    assert served.content == b"PK real checkpoint" and served.headers["content-length"] == "18"
    assert served.headers["content-type"] == "application/zip"
    assert f'filename="{run["id"]}-model.zip"' in served.headers["content-disposition"]
    for name in ("leak.zip", "db.zip", "hard.zip", "..%2F..%2Fapi.db", "%2E%2E"):
        assert admin.get(f"{base}/{name}").status_code == 404, name
    os.link(folder / "model.zip", tmp_path / "second-name.zip")  # the run's own file, linked from outside
    assert admin.get(base).json() == [] and admin.get(f"{base}/model.zip").status_code == 404

    other = make_run(admin, name="linked-folder")  # the checkpoint folder itself a link elsewhere
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    (outside / "model.zip").write_bytes(b"not this run's")
    (api.runs_dir / other["id"]).mkdir(parents=True)
    (api.runs_dir / other["id"] / "checkpoint").symlink_to(outside)
    assert admin.get(f"/api/v1/runs/{other['id']}/checkpoints").json() == []
    assert admin.get(f"/api/v1/runs/{other['id']}/checkpoints/model.zip").status_code == 404


def test_a_normalize_runs_vecnormalize_pkl_is_listed_and_served_but_no_other_pickle(
    api: ApiServer, admin: httpx.Client, tmp_path: Path
) -> None:
    run = make_run(admin, name="normalized")
    folder = api.runs_dir / run["id"] / "checkpoint"
    folder.mkdir(parents=True)
    (folder / "model.zip").write_bytes(b"PK model")
    (folder / "vecnormalize.pkl").write_bytes(b"pickled VecNormalize")
    (folder / "replay_buffer.pkl").write_bytes(b"not served")
    (folder / "state.json").write_text('{"num_timesteps": 1234}')
    base = f"/api/v1/runs/{run['id']}/checkpoints"
    listed = {c["name"]: c for c in admin.get(base).json()}
    assert set(listed) == {"model.zip", "vecnormalize.pkl"}
    assert listed["vecnormalize.pkl"]["num_timesteps"] == 1234
    response = admin.get(f"{base}/vecnormalize.pkl")
    assert response.content == b"pickled VecNormalize"
    assert response.headers["content-type"] == "application/octet-stream"
    assert admin.get(f"{base}/replay_buffer.pkl").status_code == 404
    (folder / "vecnormalize.pkl").unlink()
    (folder / "vecnormalize.pkl").symlink_to(api.db_path)  # a link under the right name: never served
    assert admin.get(f"{base}/vecnormalize.pkl").status_code == 404


def test_dot_run_ids_are_refused(admin: httpx.Client) -> None:
    before = admin.get("/api/v1/runs").json()["total"]
    for run_id in (".", "..", "..."):
        body = {"name": "dots", "run_id": run_id, "env": "Pendulum-v1"}
        assert "body.run_id" in _locs(admin.post("/api/v1/runs", json=body)), run_id
    assert admin.get("/api/v1/runs").json()["total"] == before
    for path in (
        "/api/v1/runs/%2E%2E",
        "/api/v1/runs/%2E",
        "/api/v1/runs/%2E%2E/checkpoints",
        "/api/v1/runs/%2E%2E/checkpoints/model.zip",
        "/api/v1/runs/%2E%2E/workers",
        "/api/v1/runs/%2E%2E/metrics",
    ):
        assert "path.run_id" in _locs(admin.get(path)), path
    assert "path.run_id" in _locs(admin.post("/api/v1/runs/%2E%2E/estop"))
    assert admin.get("/api/v1/runs/a.b-c_d").status_code == 404  # dots inside an id are fine
    run_id = make_run(admin, name="dotted-actor")["id"]
    register = f"/api/v1/runs/{run_id}/workers/register"
    assert "body.actor_id" in _locs(admin.post(register, json={"actor_id": ".."}))
    with pytest.raises(RegistrationError, match="invalid run id"):
        register_worker("http://127.0.0.1:9", "t", "..")
    with pytest.raises(RegistrationError, match="not a valid id"):
        validate_argv(["--run-id", "r", "--actor-id", "..", "--env", "Pendulum-v1"], "r")


def test_token_responses_are_not_cached(admin: httpx.Client) -> None:
    response = admin.post("/api/v1/users", json={"name": "cache", "role": "operator"})
    assert response.status_code == 201 and response.json()["token"].startswith("stdy_")
    assert response.headers["cache-control"] == "no-store"


def test_evaluation_videos_are_listed_and_served_but_no_link_or_other_name(
    api: ApiServer, admin: httpx.Client, tmp_path: Path
) -> None:
    run = make_run(admin, name="videos")
    folder = api.runs_dir / run["id"] / "videos"
    folder.mkdir(parents=True)
    (folder / "eval-000000002000-eval-0-1.mp4").write_bytes(b"\x00\x00\x00\x18ftypmp42")
    (folder / "eval-000000001000-eval-0-1.mp4").write_bytes(b"first")
    (folder / ".eval-000000003000-eval-0-2.mp4.part.mp4").write_bytes(b"being written")
    (folder / "notes.txt").write_bytes(b"not a video")
    (folder / "eval-000000004000-eval-0-3.mp4").symlink_to(api.db_path)
    base = f"/api/v1/runs/{run['id']}/videos"
    listed = admin.get(base).json()
    assert [(v["eval_at_step"], v["actor_id"]) for v in listed] == [(1000, "eval-0"), (2000, "eval-0")]
    served = admin.get(f"{base}/eval-000000002000-eval-0-1.mp4")
    assert served.status_code == 200 and served.headers["content-type"] == "video/mp4"
    assert served.content == b"\x00\x00\x00\x18ftypmp42"
    for name in ("eval-000000004000-eval-0-3.mp4", "notes.txt", "..%2F..%2Fapi.db", "eval-1-x-1.mp4"):
        assert admin.get(f"{base}/{name}").status_code in (404, 422), name
