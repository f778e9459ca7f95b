"""Chat annotator against a local OpenAI-compatible server: the request it sends, retries,
counted failures, and the API key never reaching logs, reports or the cache."""

from __future__ import annotations

import base64
import json
import logging
import socket
import threading
import time
from collections.abc import Callable, Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

import pytest

from deepsight.cot.__main__ import main
from deepsight.cot.annotators import SYSTEM_PROMPT, ChatAnnotator, ChatConfig
from deepsight.cot.pipeline import annotate_clips, cache_key
from tests.test_cot_clips import write_clip

KEY = "sk-test-7c1e5d0b-NEVER-LOG-ME"
ANSWER = ("Action: decelerating, the cones come closer more slowly.\n"
          "Complexity: complex - cones mark a work zone that is not on the map.\n"
          "Summary: A construction zone closes the lane ahead; slow down and pass it on the left.")


def completion(text: str) -> dict[str, Any]:
    return {"id": "x", "object": "chat.completion", "model": "test-vlm",
            "choices": [{"index": 0, "message": {"role": "assistant", "content": text}, "finish_reason": "stop"}]}


class FakeChat:
    """A chat server on 127.0.0.1 that records requests and answers from a script:
    each item is (status, body) with body a dict, bytes, or a function of the request
    headers; `delay` seconds before answering. When the script is empty it answers ANSWER."""

    def __init__(self) -> None:
        self.requests: list[dict[str, Any]] = []
        self.script: list[tuple[int, Any]] = []
        self.delay = 0.0
        fake = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self) -> None:  # noqa: N802 (http.server's name)
                body = self.rfile.read(int(self.headers["Content-Length"]))
                headers = {k.title(): v for k, v in self.headers.items()}  # HTTP names are case-blind
                fake.requests.append({"path": self.path, "headers": headers, "body": json.loads(body)})
                status, reply = fake.script.pop(0) if fake.script else (200, completion(ANSWER))
                if callable(reply):
                    reply = reply(headers)
                data = reply if isinstance(reply, bytes) else json.dumps(reply).encode()
                time.sleep(fake.delay)
                try:
                    self.send_response(status)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(data)))
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):  # the client gave up (timeout test)
                    pass

            def log_message(self, *args: Any) -> None:
                pass

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.server.daemon_threads = True
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}/v1"
        self.thread = threading.Thread(target=self.server.serve_forever, args=(0.05,), daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()


@pytest.fixture
def server(monkeypatch: pytest.MonkeyPatch) -> Iterator[FakeChat]:
    monkeypatch.setenv("DEEPSIGHT_COT_API_KEY", KEY)
    for var in ("NO_PROXY", "no_proxy"):  # a CI proxy must not intercept 127.0.0.1
        monkeypatch.setenv(var, "127.0.0.1,localhost")
    s = FakeChat()
    yield s
    s.close()


def chat(url: str, **kw: Any) -> ChatAnnotator:
    return ChatAnnotator(ChatConfig(url=url, model="test-vlm", timeout_s=5, retries=2, **kw))


def clip_of(tmp_path: Path, n: int = 25) -> Path:
    return write_clip(tmp_path / "clips", "ConstructionObstacle_Town05_Route30_Weather2", speeds=[6.0] * n,
                      scene_labels=False)  # real Bench2Drive clips have none: the chat annotator needs none


def test_request_format(server: FakeChat, tmp_path: Path) -> None:
    clip = clip_of(tmp_path)
    idx = annotate_clips([clip], chat(server.url), tmp_path / "cache", frames=[(clip, 24), (clip, 3)],
                         progress=False)
    assert len(server.requests) == 2
    second, first = server.requests  # a clip's frames go in order: frame 3, then frame 24
    req = first
    assert req["path"] == "/v1/chat/completions"
    assert req["headers"]["Authorization"] == f"Bearer {KEY}"
    assert req["headers"]["Content-Type"] == "application/json"
    body = first["body"]
    assert body["model"] == "test-vlm" and body["temperature"] == 0.0 and body["max_tokens"] == 400
    assert body["messages"][0] == {"role": "system", "content": SYSTEM_PROMPT}
    user = body["messages"][1]
    assert user["role"] == "user"
    text, *images = user["content"]
    assert text["type"] == "text"
    for needle in ("Action:", "Complexity:", "Summary:", "follow the lane", "-2.0 s, -1.0 s, -0.5 s"):
        assert needle in text["text"]
    sent = [base64.b64decode(i["image_url"]["url"].removeprefix("data:image/jpeg;base64,")) for i in images]
    files = [(clip / "camera" / "rgb_front" / f"{f:05d}.jpg").read_bytes() for f in (4, 14, 19, 24)]
    assert sent == files  # history oldest first, then the current frame
    assert len(second["body"]["messages"][1]["content"]) == 2  # frame 3: no history yet
    assert "no earlier frames" in second["body"]["messages"][1]["content"][0]["text"]
    rec = idx.get(clip, 24)
    assert rec.kept and rec.complex and rec.summary == (
        "A construction zone closes the lane ahead; slow down and pass it on the left.")
    assert idx.report.annotated == 2 and idx.report.annotator_errors == {}


def test_http_500_then_success_is_retried(server: FakeChat, tmp_path: Path, caplog) -> None:
    clip = clip_of(tmp_path, 3)
    server.script = [(500, {"error": "overloaded"})]
    with caplog.at_level(logging.INFO):
        idx = annotate_clips([clip], chat(server.url), tmp_path / "cache", frames=[(clip, 2)], progress=False)
    assert len(server.requests) == 2
    assert idx.get(clip, 2).kept and idx.report.annotator_errors == {}
    assert "Retrying request" in caplog.text  # the openai client's retry, logged


def test_failures_are_counted_per_frame_and_not_cached(server: FakeChat, tmp_path: Path) -> None:
    clip = clip_of(tmp_path, 5)
    server.script = [
        (200, {"choices": []}),  # frame 0: malformed
        (200, b"<html>gateway</html>"),  # frame 1: not JSON
        (401, {"error": "bad key"}),  # frame 2: not retried
        (503, {}), (503, {}), (503, {}),  # frame 3: retries exhausted
    ]  # frame 4: fine
    idx = annotate_clips([clip], chat(server.url), tmp_path / "cache", progress=False)
    r = idx.report
    assert r.annotator_errors == {"malformed_response": 2, "http_401": 1, "http_503": 1}
    assert len(server.requests) == 1 + 1 + 1 + 3 + 1
    assert [f["reason"] for f in r.failures] == [
        "error:malformed_response", "error:malformed_response", "error:http_401", "error:http_503"]
    assert all(f["detail"] for f in r.failures) and r.dropped == 4 and r.kept_complex == 1
    cached = (tmp_path / "cache" / cache_key(chat(server.url)) / f"{clip.name}.jsonl").read_text().splitlines()
    assert [json.loads(x)["frame"] for x in cached[1:]] == [4]


def test_timeout_and_unreachable_server(server: FakeChat, tmp_path: Path) -> None:
    clip = clip_of(tmp_path, 2)
    server.delay = 1.0
    slow = ChatAnnotator(ChatConfig(url=server.url, model="m", timeout_s=0.2, retries=1))
    idx = annotate_clips([clip], slow, tmp_path / "cache", frames=[(clip, 1)], progress=False)
    assert idx.report.annotator_errors == {"timeout": 1} and len(server.requests) == 2
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    idx = annotate_clips([clip], chat(f"http://127.0.0.1:{port}/v1"), tmp_path / "cache", frames=[(clip, 0)],
                         progress=False)
    assert idx.report.annotator_errors == {"network": 1}
    assert "cannot reach" in idx.report.failures[0]["detail"]


def _echo_auth(status: int) -> tuple[int, Callable[[dict], dict]]:
    """A careless server that echoes the request's Authorization header in its error."""
    return status, lambda headers: {"error": f"rejected {headers.get('Authorization')}"}


def test_api_key_never_reaches_logs_reports_or_cache(server: FakeChat, tmp_path: Path, caplog, capsys) -> None:
    caplog.set_level(logging.DEBUG)
    clip_of(tmp_path, 4)
    server.script = [_echo_auth(500), _echo_auth(400)]  # frame 0 retried then fails; frames 1-3 fine
    out = tmp_path / "report.json"
    rc = main([str(tmp_path / "clips"), "--annotator", "chat", "--quiet", "--out", str(out),
               f"cot.chat.url={server.url}", "cot.chat.model=test-vlm",
               f"paths.root={tmp_path}"])
    assert rc == 1  # one frame failed: the exit status says so
    assert "Retrying request" in caplog.text  # the client (and httpx) logged at DEBUG: checked for the key below
    printed = capsys.readouterr()
    report = json.loads(out.read_text())
    assert report["report"]["annotator_errors"] == {"http_400": 1}
    assert "***" in report["report"]["failures"][0]["detail"]
    cache_files = list((tmp_path / "data" / "cache" / "cot").rglob("*"))
    assert any(p.suffix == ".jsonl" for p in cache_files)
    texts = [caplog.text, printed.out, printed.err, out.read_text()]
    texts += [p.read_text() for p in cache_files if p.is_file()]
    assert all(KEY not in t for t in texts)
    ann = chat(server.url)
    assert KEY not in repr(ann) and KEY not in json.dumps(ann.fingerprint()) and KEY not in cache_key(ann)


def test_key_handling(server: FakeChat, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # the cache key ignores transport settings and the key itself
    assert cache_key(chat(server.url)) == cache_key(chat("http://other:9/v1", ))
    monkeypatch.setenv("DEEPSIGHT_COT_API_KEY", "another-key")
    assert cache_key(chat(server.url)) == cache_key(ChatAnnotator(ChatConfig(url=server.url, model="test-vlm")))
    assert cache_key(chat(server.url)) != cache_key(chat(server.url, temperature=0.7))
    monkeypatch.delenv("DEEPSIGHT_COT_API_KEY")
    with pytest.raises(ValueError, match="DEEPSIGHT_COT_API_KEY"):
        chat(server.url)
    # a server without a key: no Authorization header at all
    clip = clip_of(tmp_path, 1)
    annotate_clips([clip], chat(server.url, api_key_env=None), tmp_path / "cache", progress=False)
    assert "Authorization" not in server.requests[-1]["headers"]


def test_credentials_in_the_url_stay_out_of_logs_and_keys(server: FakeChat) -> None:
    ann = ChatAnnotator(ChatConfig(url="https://user:PW-SECRET@example.org:8443/v1?key=Q-SECRET", api_key_env=None))
    assert ann.endpoint == "https://user:PW-SECRET@example.org:8443/v1/chat/completions?key=Q-SECRET"
    assert "SECRET" not in repr(ann) and "SECRET" not in cache_key(ann)
    assert repr(ann) == ("ChatAnnotator(url='https://example.org:8443/v1/chat/completions', "
                         "model='Qwen3-VL-235B-A22B-Instruct')")


def test_parallel_workers(server: FakeChat, tmp_path: Path) -> None:
    clip = clip_of(tmp_path, 8)
    idx = annotate_clips([clip], chat(server.url), tmp_path / "cache", workers=4, progress=False)
    assert len(server.requests) == 8 and idx.report.kept_complex == 8
    sent = sorted(base64.b64decode(r["body"]["messages"][1]["content"][-1]["image_url"]["url"].split(",")[1])
                  for r in server.requests)
    assert sent == sorted((clip / "camera" / "rgb_front" / f"{f:05d}.jpg").read_bytes() for f in range(8))


def test_a_nuscenes_scene_is_annotated_from_its_keyframes(server: FakeChat, tmp_path: Path) -> None:
    """A nuScenes scene has no clip folder: the request carries its CAM_FRONT keyframe JPEGs
    (samples/), 2.0 / 1.0 / 0.5 s back at 2 Hz (keyframes t-4, t-2, t-1), and the cache keys
    on the scene's own records."""
    from deepsight.data.clips import find_clips
    from tests.nuscenes_fixture import write_nuscenes

    scene = find_clips(write_nuscenes(tmp_path / "nuscenes"), ("rgb_front",), "nuscenes").clips[1]
    idx = annotate_clips([scene], chat(server.url), tmp_path / "cache", frames=[(scene, 5)], progress=False)
    (req,) = server.requests
    text, *images = req["body"]["messages"][1]["content"]
    assert "-2.0 s, -1.0 s, -0.5 s" in text["text"]
    sent = [base64.b64decode(i["image_url"]["url"].removeprefix("data:image/jpeg;base64,")) for i in images]
    assert sent == [scene.image_path("rgb_front", f).read_bytes() for f in (1, 3, 4, 5)]
    assert all("samples/CAM_FRONT" in str(scene.image_path("rgb_front", f)) for f in (1, 5))
    assert idx.get(scene, 5).kept and idx.report.annotated == 1
    again = annotate_clips([scene], chat(server.url), tmp_path / "cache", frames=[(scene, 5)], progress=False)
    assert len(server.requests) == 1 and again.get(scene, 5).summary == idx.get(scene, 5).summary  # cached
