"""Vision-language model backends behind one small interface, with record and replay.

- :class:`OpenAIChatVLM` speaks the OpenAI chat-completions protocol (OpenAI, vLLM, Ollama,
  llama.cpp server, ...): images go as base64 PNG data URLs; base URL, model and key come from
  :class:`VLMConfig` or the environment; every request has a timeout and bounded retries.
- :class:`RecordingVLM` saves every query and answer to a JSONL file; :class:`ReplayVLM` answers
  from such a file, so an experiment run against a paid VLM can be rerun and audited offline.

A backend never raises for a bad answer or an unreachable server: :meth:`VLM.ask` returns a
:class:`VLMReply` whose ``text`` is ``None`` and whose ``error`` says what went wrong, and the
detector falls back safely.
"""

from __future__ import annotations

import base64
import hashlib
import http.client
import json
import os
import socket
import time
import urllib.error
import urllib.request
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

from ms_graspcorrect.jsonl import append_row


@dataclass
class VLMReply:
    """One answer: ``text`` (None when no usable answer came), time, attempts and any error."""

    text: str | None
    seconds: float = 0.0
    attempts: int = 1
    error: str | None = None


class VLM(Protocol):
    name: str

    def ask(self, prompt: str, images: Sequence[np.ndarray] = ()) -> VLMReply:
        """Answer ``prompt`` about ``images`` (H, W, 3) uint8 RGB arrays."""


def png_data_url(image: np.ndarray) -> str:
    """An RGB uint8 image as a ``data:image/png;base64,...`` URL."""
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"expected an (H, W, 3) uint8 RGB image; got {image.dtype} {image.shape}")
    ok, buf = cv2.imencode(".png", image[:, :, ::-1])
    if not ok:
        raise ValueError("PNG encoding failed")
    return "data:image/png;base64," + base64.b64encode(buf.tobytes()).decode("ascii")


def query_key(prompt: str, images: Sequence[np.ndarray]) -> str:
    """A stable id of a query: sha256 over the prompt and the images' pixels and shapes."""
    h = hashlib.sha256(prompt.encode("utf-8"))
    for im in images:
        h.update(str(im.shape).encode())
        h.update(np.ascontiguousarray(im).tobytes())
    return h.hexdigest()


@dataclass
class VLMConfig:
    """Settings of an OpenAI-compatible chat-completions endpoint.

    Attributes:
        base_url: e.g. ``https://api.openai.com/v1``, ``http://localhost:11434/v1`` (Ollama),
            ``http://localhost:8000/v1`` (vLLM). Default: ``$OPENAI_BASE_URL``.
        model: model name. Default: ``$GRASPCORRECT_VLM_MODEL``, else ``gpt-4o``.
        api_key: bearer token. Default: ``$OPENAI_API_KEY`` (may be empty for local servers).
        timeout_s: per-request timeout.
        max_retries: extra attempts after a timeout, connection error, HTTP 429 or 5xx.
        backoff_s: first wait between attempts; doubles each retry.
        temperature, max_tokens: sampling settings sent with each request.
    """

    base_url: str | None = None
    model: str | None = None
    api_key: str | None = None
    timeout_s: float = 60.0
    max_retries: int = 2
    backoff_s: float = 1.0
    temperature: float = 0.0
    max_tokens: int = 512

    def __post_init__(self):
        self.base_url = (self.base_url or os.environ.get("OPENAI_BASE_URL") or "").rstrip("/")
        self.model = self.model or os.environ.get("GRASPCORRECT_VLM_MODEL") or "gpt-4o"
        self.api_key = self.api_key if self.api_key is not None else os.environ.get("OPENAI_API_KEY", "")
        if not self.base_url:
            raise ValueError("VLMConfig.base_url is not set: pass base_url or set OPENAI_BASE_URL "
                             "(e.g. https://api.openai.com/v1 or http://localhost:11434/v1)")
        if not self.base_url.startswith(("http://", "https://")):
            raise ValueError(f"VLMConfig.base_url must start with http:// or https://; got {self.base_url!r}")
        if self.timeout_s <= 0 or self.max_retries < 0 or self.backoff_s < 0:
            raise ValueError("VLMConfig needs timeout_s > 0, max_retries >= 0 and backoff_s >= 0")


class OpenAIChatVLM:
    """Chat-completions client; see :class:`VLMConfig` for the settings."""

    def __init__(self, config: VLMConfig | None = None):
        self.config = config or VLMConfig()
        self.name = f"openai-chat:{self.config.model}"

    def _request(self, prompt: str, images: Sequence[np.ndarray]) -> urllib.request.Request:
        content = [{"type": "text", "text": prompt}]
        content += [{"type": "image_url", "image_url": {"url": png_data_url(im)}} for im in images]
        body = {
            "model": self.config.model,
            "messages": [{"role": "user", "content": content}],
            "temperature": self.config.temperature,
            "max_tokens": self.config.max_tokens,
        }
        headers = {"Content-Type": "application/json"}
        if self.config.api_key:
            headers["Authorization"] = f"Bearer {self.config.api_key}"
        return urllib.request.Request(f"{self.config.base_url}/chat/completions",
                                      data=json.dumps(body).encode(), headers=headers, method="POST")

    def ask(self, prompt: str, images: Sequence[np.ndarray] = ()) -> VLMReply:
        request = self._request(prompt, images)
        start, error, wait = time.perf_counter(), None, self.config.backoff_s
        attempts = 0
        for attempt in range(self.config.max_retries + 1):
            attempts = attempt + 1
            retryable = True
            try:
                with urllib.request.urlopen(request, timeout=self.config.timeout_s) as resp:
                    payload = json.loads(resp.read().decode("utf-8"))
                text = _message_text(payload)
                if text is not None:
                    return VLMReply(text, time.perf_counter() - start, attempts)
                error = f"no message content in the response: {str(payload)[:200]}"
            except urllib.error.HTTPError as e:
                error = f"HTTP {e.code}: {e.read()[:200].decode('utf-8', 'replace')}"
                retryable = e.code == 429 or e.code >= 500
            except (urllib.error.URLError, socket.timeout, TimeoutError, http.client.HTTPException, OSError) as e:
                # URLError, timeouts, refused/reset connections, TLS errors, a non-HTTP or truncated reply.
                error = f"{type(e).__name__}: {getattr(e, 'reason', e)}"
            except (json.JSONDecodeError, UnicodeDecodeError) as e:
                error = f"the response is not JSON: {e}"
            if not retryable or attempt == self.config.max_retries:
                break
            time.sleep(wait)
            wait *= 2
        return VLMReply(None, time.perf_counter() - start, attempts, error)


def _message_text(payload) -> str | None:
    try:
        content = payload["choices"][0]["message"]["content"]
    except (KeyError, IndexError, TypeError):
        return None
    if isinstance(content, list):  # some servers return content parts
        content = "".join(str(p.get("text") or "") for p in content if isinstance(p, dict))
    return content if isinstance(content, str) and content.strip() else None


@dataclass
class RecordingVLM:
    """Wraps a backend and appends every query and reply to ``path`` (JSONL, fsynced)."""

    inner: VLM
    path: Path
    name: str = field(init=False)

    def __post_init__(self):
        self.path = Path(self.path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.name = f"recording({self.inner.name})"

    def ask(self, prompt: str, images: Sequence[np.ndarray] = ()) -> VLMReply:
        reply = self.inner.ask(prompt, images)
        row = dict(key=query_key(prompt, images), backend=self.inner.name, prompt=prompt,
                   image_shapes=[list(im.shape) for im in images], text=reply.text, error=reply.error,
                   seconds=reply.seconds, attempts=reply.attempts)
        with self.path.open("a") as f:
            append_row(f, row)
        return reply


class ReplayVLM:
    """Answers queries from a :class:`RecordingVLM` file; an unrecorded query is an error."""

    def __init__(self, path: Path | str):
        self.path = Path(path)
        if not self.path.exists():
            raise FileNotFoundError(f"no VLM recording at {self.path}")
        self.answers: dict[str, dict] = {}
        for line_no, line in enumerate(self.path.read_text().splitlines(), 1):
            if not line.strip():
                continue
            try:
                row = json.loads(line)
                self.answers[row["key"]] = row
            except (json.JSONDecodeError, KeyError) as e:
                raise ValueError(f"{self.path}: line {line_no} is not a VLM recording row ({e})") from None
        self.name = f"replay({self.path.name})"

    def ask(self, prompt: str, images: Sequence[np.ndarray] = ()) -> VLMReply:
        key = query_key(prompt, images)
        row = self.answers.get(key)
        if row is None:
            raise KeyError(f"{self.path} has no answer for query {key[:12]} (prompt starts "
                           f"{prompt[:60]!r}); the scene or the prompt differs from the recorded run")
        return VLMReply(row["text"], 0.0, 1, row.get("error"))
