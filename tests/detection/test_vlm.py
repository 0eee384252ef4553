"""The chat-completions client against a real HTTP server on 127.0.0.1, and record/replay."""

from __future__ import annotations

import base64

import cv2
import numpy as np
import pytest

from ms_graspcorrect.detection.prompts import parse_jaw_descriptions, parse_points, vqa_prompt
from ms_graspcorrect.detection.vlm import OpenAIChatVLM, RecordingVLM, ReplayVLM, VLMConfig

from .chat_server import ChatServer, RawServer


@pytest.fixture()
def server():
    with ChatServer() as s:
        yield s


def image(seed=0):
    return np.random.default_rng(seed).integers(0, 255, (32, 48, 3), dtype=np.uint8)


def client(url, **kw):
    return OpenAIChatVLM(VLMConfig(base_url=url, model="test-model", api_key="sk-test", backoff_s=0.01, **kw))


def test_request_carries_prompt_and_decodable_png(server):
    server.script = [("ok", 'I pick these. {"points": [2, 5, 7]}')]
    im = image()
    prompt = vqa_prompt("the left edge", top_n=3, right_jaw=True)
    reply = client(server.url).ask(prompt, [im])
    assert reply.text.endswith('{"points": [2, 5, 7]}') and reply.error is None and reply.attempts == 1
    req = server.requests[0]
    assert req["path"] == "/v1/chat/completions"
    assert req["headers"]["Authorization"] == "Bearer sk-test"
    body = req["body"]
    assert body["model"] == "test-model"
    text, picture = body["messages"][0]["content"]
    assert text["text"] == prompt and "red circle indicates the left gripper" in text["text"]
    url = picture["image_url"]["url"]
    assert url.startswith("data:image/png;base64,")
    decoded = cv2.imdecode(np.frombuffer(base64.b64decode(url.split(",", 1)[1]), np.uint8), cv2.IMREAD_COLOR)
    np.testing.assert_array_equal(decoded[:, :, ::-1], im)  # lossless, RGB order kept
    assert parse_points(reply.text, 10, 3).ids == (2, 5, 7)


def test_http_500_is_retried_then_succeeds(server):
    server.script = [("status", 500), ("status", 503), ("ok", '{"points": [1]}')]
    reply = client(server.url, max_retries=2).ask("q", [image()])
    assert reply.text == '{"points": [1]}' and reply.attempts == 3


def test_http_500_forever_gives_no_answer_not_an_exception(server):
    server.script = [("status", 500)] * 3
    reply = client(server.url, max_retries=2).ask("q")
    assert reply.text is None and "HTTP 500" in reply.error and reply.attempts == 3


def test_client_errors_are_not_retried(server):
    server.script = [("status", 401), ("ok", "never asked")]
    reply = client(server.url, max_retries=3).ask("q")
    assert reply.text is None and "HTTP 401" in reply.error and reply.attempts == 1


def test_timeout_is_retried_and_bounded(server):
    server.script = [("sleep", 1.0), ("sleep", 1.0)]
    reply = client(server.url, timeout_s=0.2, max_retries=1).ask("q")
    assert reply.text is None and reply.attempts == 2 and reply.seconds < 1.5
    assert "timed out" in reply.error.lower() or "timeout" in reply.error.lower()


def test_malformed_and_empty_responses(server):
    server.script = [("garbage", "<html>oops</html>"), ("empty", None)]
    reply = client(server.url, max_retries=1).ask("q")
    assert reply.text is None and reply.attempts == 2 and "no message content" in reply.error


@pytest.mark.parametrize("reply", [b"garbage that is not HTTP\r\n\r\n",
                                   b"HTTP/1.1 200 OK\r\nContent-Length: 500\r\n\r\n{\"choices\""])
def test_non_http_and_truncated_replies_give_an_error_reply(reply):
    with RawServer(reply) as raw:
        r = client(raw.url, max_retries=1, timeout_s=2).ask("q")
    assert r.text is None and r.attempts == 2 and r.error


def test_content_parts_with_null_text(server):
    server.script = [("parts", '{"points": [3]}')]
    assert client(server.url).ask("q").text == '{"points": [3]}'


def test_unreachable_server_gives_an_error_reply():
    reply = client("http://127.0.0.1:9/v1", timeout_s=0.5, max_retries=1).ask("q")
    # A refused connection is not transient: no retry.
    assert reply.text is None and reply.attempts == 1 and reply.kind == "connection-refused"
    assert reply.error.startswith("connection refused")


def test_config_errors(monkeypatch):
    monkeypatch.delenv("OPENAI_BASE_URL", raising=False)
    with pytest.raises(ValueError, match="base_url is not set"):
        VLMConfig()
    with pytest.raises(ValueError, match="must start with http"):
        VLMConfig(base_url="localhost:8000")
    monkeypatch.setenv("OPENAI_BASE_URL", "http://127.0.0.1:1/v1/")
    monkeypatch.setenv("GRASPCORRECT_VLM_MODEL", "llava")
    cfg = VLMConfig()
    assert cfg.base_url == "http://127.0.0.1:1/v1" and cfg.model == "llava"


def test_record_then_replay_offline(server, tmp_path):
    server.script = [("ok", '{"points": [4]}'), ("ok", "Left: Position the left gripper on the rim. "
                                                         "Right: Position the right gripper opposite.")]
    path = tmp_path / "vlm.jsonl"
    rec = RecordingVLM(client(server.url), path)
    a = rec.ask("first", [image(1)])
    b = rec.ask("second", [image(2)])
    replay = ReplayVLM(path)
    assert replay.ask("first", [image(1)]).text == a.text
    assert replay.ask("second", [image(2)]).text == b.text
    assert len(server.requests) == 2  # replay asked nobody
    with pytest.raises(KeyError, match="has no answer for query"):
        replay.ask("first", [image(3)])
    path.write_text(path.read_text() + "not json\n")
    with pytest.raises(ValueError, match=r"line 3 is not a VLM recording row"):
        ReplayVLM(path)


@pytest.mark.parametrize("text, expected, rule", [
    ('Because... {"points": [3, 1, 8]}', (3, 1, 8), "json"),
    ('{"points": [3, 99, 3, -1, 2]}', (3, 2), "json"),
    ('points: [4, 5', (4, 5), "numbers"),  # a truncated answer still names its points
    ("scores 0.5 and 0.25", (), "none"),
    ("points: [4, 5]", (4, 5), "json-like"),
    ("I choose 6 and 2.", (6, 2), "numbers"),
    ("", (), "none"),
    (None, (), "none"),
    ('{"points": ["7", "x"]}', (7,), "json"),
    ('{"points": [Infinity, 1e400, 2]}', (2,), "json"),
    ('{"points": [1.9, true, 4.0]}', (4,), "json"),
])
def test_parse_points(text, expected, rule):
    parsed = parse_points(text, num_candidates=10, top_n=3)
    assert parsed.ids == expected and parsed.rule == rule


def test_parse_jaw_descriptions():
    text = ("Let's think. Left: [Position the left gripper on the ring's near wall, 1 cm from the corner]. "
            "Right: [Position the right gripper on the inner face of the same wall]")
    d = parse_jaw_descriptions(text)
    assert d.rule == "format" and d.left.startswith("Position the left gripper") and "inner face" in d.right
    assert parse_jaw_descriptions("no idea").rule == "generic"
    md = "**Left:** Position the left gripper 1.5 cm from the edge. **Right:** Position the right gripper opposite."
    d = parse_jaw_descriptions(md)
    assert d.rule == "format" and "1.5 cm" in d.left
    loose = "First, Position the left gripper 1.5 cm inside. Then Position the right gripper 2.5 cm across."
    d = parse_jaw_descriptions(loose)
    assert d.rule == "sentences" and d.left.endswith("1.5 cm inside") and "2.5 cm across" in d.right
