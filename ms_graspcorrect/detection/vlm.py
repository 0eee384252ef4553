"""Vision-language model backends behind one small interface, with record and replay.

- :class:`OpenAIChatVLM` speaks the OpenAI chat-completions protocol (OpenAI, vLLM, Ollama,
  llama.cpp server, ...): images go as base64 PNG data URLs; base URL, model and key come from
  :class:`VLMConfig` or the environment; every request has a timeout and bounded retries, and a
  circuit breaker stops asking an endpoint that keeps failing (see :class:`OpenAIChatVLM`).
- :class:`RecordingVLM` saves every query and answer to a JSONL file; :class:`ReplayVLM` answers
  from such a file, so an experiment run against a paid VLM can be rerun and audited offline.

A backend never raises for a bad answer or an unreachable server: :meth:`VLM.ask` returns a
:class:`VLMReply` whose ``text`` is ``None``, whose ``kind`` classifies the failure and whose
``error`` says what went wrong (never the API key), and the detector falls back safely.
"""

from __future__ import annotations

import base64
import hashlib
import http.client
import json
import logging
import os
import socket
import time
import urllib.error
import urllib.parse
import urllib.request
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

from ms_graspcorrect.jsonl import append_row, open_append

log = logging.getLogger(__name__)

#: Failure kinds that mean "the endpoint cannot answer now": they count towards the circuit breaker.
TRANSPORT_KINDS = ("connection-refused", "timeout", "network", "http-401", "http-403", "http-429", "http-5xx")


@dataclass
class VLMReply:
    """One answer: ``text`` (None when no usable answer came), time, attempts (HTTP requests
    made: 0 when the circuit breaker answered) and, on failure, its ``kind`` (one of
    :data:`TRANSPORT_KINDS`, ``http-4xx``, ``unparseable`` or ``circuit-open``) and ``error``, a
    short message (``connection refused ...``, ``HTTP 401: ...``, ``unparseable answer: ...``)."""

    text: str | None
    seconds: float = 0.0
    attempts: int = 1
    error: str | None = None
    kind: str | None = None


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
        max_retries: extra attempts after a timeout, a dropped connection, a malformed reply,
            HTTP 429 or 5xx; a refused connection, HTTP 401/403 and other 4xx are not retried.
        backoff_s: first wait between attempts; doubles each retry.
        temperature, max_tokens: sampling settings sent with each request.
        failure_threshold: after this many consecutive failed requests of a transport kind
            (:data:`TRANSPORT_KINDS`: refused, timed out, HTTP 401/403/429/5xx, ...) the circuit
            breaker opens: for ``cooldown_s`` every query is answered at once with
            ``kind="circuit-open"`` and no request; then one request probes the endpoint.
        cooldown_s: how long the breaker stays open (0: never open it).
    """

    base_url: str | None = None
    model: str | None = None
    api_key: str | None = field(default=None, repr=False)
    timeout_s: float = 60.0
    max_retries: int = 2
    backoff_s: float = 1.0
    temperature: float = 0.0
    max_tokens: int = 512
    failure_threshold: int = 3
    cooldown_s: float = 60.0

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
        if self.failure_threshold < 1 or self.cooldown_s < 0:
            raise ValueError("VLMConfig needs failure_threshold >= 1 and cooldown_s >= 0")

    @property
    def public_url(self) -> str:
        """``base_url`` without user info, query or fragment (safe to log and record)."""
        return public_url(self.base_url)


def public_url(url: str) -> str:
    """``url`` without user info, query and fragment, which may carry credentials."""
    parts = urllib.parse.urlsplit(url)
    host = parts.hostname or ""
    if ":" in host:
        host = f"[{host}]"
    try:
        port = parts.port
    except ValueError:
        port = None
    return urllib.parse.urlunsplit((parts.scheme, host + (f":{port}" if port else ""), parts.path, "", ""))


class OpenAIChatVLM:
    """Chat-completions client; see :class:`VLMConfig` for the settings.

    Its ``name`` (``openai-chat:<model>@<base URL>``) is what detections and records name as the
    backend. A circuit breaker guards the endpoint: after ``failure_threshold`` consecutive
    transport failures it logs one warning and for ``cooldown_s`` answers every query at once with
    ``kind="circuit-open"`` (so that the detector's offline fallback answers without waiting); a
    refused port then costs milliseconds a grasp, not the retries' seconds per call.
    """

    def __init__(self, config: VLMConfig | None = None):
        self.config = config or VLMConfig()
        self.url = self.config.public_url
        self.name = f"openai-chat:{self.config.model}@{self.url}"
        self._failures = 0  # consecutive transport failures
        self._open_until = 0.0  # time.monotonic() until which the breaker is open
        self._last = ""  # the last transport failure's message
        self._warned: set[str] = set()

    @property
    def circuit_open(self) -> bool:
        return time.monotonic() < self._open_until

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
        start = time.perf_counter()
        if self.circuit_open:
            return VLMReply(None, 0.0, 0, self._open_message(), "circuit-open")
        request = self._request(prompt, images)
        wait, attempts, kind, error = self.config.backoff_s, 0, None, None
        for attempt in range(self.config.max_retries + 1):
            attempts = attempt + 1
            try:
                with urllib.request.urlopen(request, timeout=self.config.timeout_s) as resp:
                    payload = json.loads(resp.read().decode("utf-8"))
                text = _message_text(payload)
                if text is not None:
                    self._succeeded()
                    return VLMReply(text, time.perf_counter() - start, attempts)
                kind, retry = "unparseable", True
                error = f"unparseable answer: no message content in the response: {str(payload)[:200]}"
            except Exception as e:  # noqa: BLE001 (classified below; anything else re-raises)
                kind, error, retry = self._classify(e)
            error = self._redact(error)
            if kind in TRANSPORT_KINDS:
                self._failed(kind, error)
            else:
                self._failures = 0  # the endpoint answered (a bad request or a bad body): it is reachable
            if not retry or attempt == self.config.max_retries or self.circuit_open:
                break
            time.sleep(wait)
            wait *= 2
        return VLMReply(None, time.perf_counter() - start, attempts, error, kind)

    def _classify(self, e: Exception) -> tuple[str, str, bool]:
        """(kind, short message, worth a retry) of a failed request."""
        if isinstance(e, urllib.error.HTTPError):
            try:
                body = e.read()[:200].decode("utf-8", "replace")
            except (OSError, http.client.HTTPException):
                body = "(no body)"
            kind = {401: "http-401", 403: "http-403", 429: "http-429"}.get(e.code)
            kind = kind or ("http-5xx" if e.code >= 500 else "http-4xx")
            return kind, f"HTTP {e.code}: {body}", e.code == 429 or e.code >= 500
        if isinstance(e, (json.JSONDecodeError, UnicodeDecodeError)):
            return "unparseable", f"unparseable answer: the response is not JSON ({e})", True
        reason = e.reason if isinstance(e, urllib.error.URLError) else e
        if isinstance(reason, ConnectionRefusedError):
            return "connection-refused", f"connection refused at {self.url}", False
        if isinstance(reason, (socket.timeout, TimeoutError)):
            return "timeout", f"timed out after {self.config.timeout_s:g} s ({reason})", True
        if isinstance(reason, socket.gaierror):
            return "network", f"cannot resolve the host of {self.url} ({reason})", False
        if isinstance(e, (urllib.error.URLError, http.client.HTTPException, OSError)):
            # Reset or dropped connections, TLS errors, a non-HTTP or truncated reply.
            return "network", f"{type(e).__name__}: {reason}", True
        raise e

    def _redact(self, text: str) -> str:
        key = self.config.api_key
        return text.replace(key, "***") if key and len(key) >= 4 else text

    def _failed(self, kind: str, error: str) -> None:
        c = self.config
        self._failures += 1
        self._last = error.split(":")[0] if kind.startswith("http") else error
        if kind in ("http-401", "http-403") and kind not in self._warned:
            self._warned.add(kind)
            log.warning("VLM at %s refused the request with HTTP %s (check the API key and its variable); "
                        "not retrying", self.url, kind[-3:])
        if self._failures >= c.failure_threshold and c.cooldown_s > 0:
            self._open_until = time.monotonic() + c.cooldown_s
            msg = ("VLM at %s unreachable after %d failures (last: %s); using the offline fallback for %g s",
                   self.url, self._failures, self._last, c.cooldown_s)
            if "open" not in self._warned:
                self._warned.add("open")
                log.warning(*msg)
            else:
                log.info(*msg)

    def _succeeded(self) -> None:
        if self._failures >= self.config.failure_threshold:
            log.info("VLM at %s answers again", self.url)
        self._failures = 0

    def _open_message(self) -> str:
        left = self._open_until - time.monotonic()
        return (f"VLM at {self.url} unreachable after {self._failures} failures "
                f"(last: {self._last}); next try in {left:.0f} s")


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
                   kind=reply.kind, seconds=reply.seconds, attempts=reply.attempts)
        with open_append(self.path) as f:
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
        return VLMReply(row["text"], 0.0, 1, row.get("error"), row.get("kind"))
