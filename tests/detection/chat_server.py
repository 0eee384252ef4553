"""A real chat-completions HTTP server on 127.0.0.1 for the VLM client tests.

Each request pops the next behaviour from a script: ``("ok", text)``, ``("status", code)``,
``("garbage", body)``, ``("sleep", seconds)``, ``("empty", None)``, ``("parts", text)``,
``("echo-auth", code)`` (that status, the request's Authorization header in the body, as a careless
server might). Requests are recorded. :class:`RawServer` answers with raw bytes that are not valid HTTP.
"""

from __future__ import annotations

import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer


class ChatServer:
    def __init__(self):
        self.script: list[tuple[str, object]] = []
        self.requests: list[dict] = []
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):  # keep pytest output clean
                pass

            def do_POST(self):
                body = self.rfile.read(int(self.headers.get("Content-Length", 0)))
                server.requests.append(dict(path=self.path, headers=dict(self.headers), body=json.loads(body)))
                kind, arg = server.script.pop(0) if server.script else ("ok", "default answer")
                if kind == "sleep":
                    time.sleep(float(arg))
                    kind, arg = "ok", "late answer"
                if kind == "status":
                    self.send_response(int(arg))
                    self.end_headers()
                    self.wfile.write(b'{"error": "scripted"}')
                    return
                if kind == "echo-auth":
                    self.send_response(int(arg))
                    self.end_headers()
                    self.wfile.write(json.dumps({"error": f"bad credentials {self.headers.get('Authorization')}"}).encode())
                    return
                if kind == "garbage":
                    payload = str(arg).encode()
                elif kind == "parts":  # content as a list of parts, one with a null text
                    parts = [{"type": "text", "text": None}, {"type": "text", "text": arg}]
                    payload = json.dumps({"choices": [{"message": {"role": "assistant", "content": parts}}]}).encode()
                else:
                    content = "" if kind == "empty" else arg
                    payload = json.dumps({"choices": [{"message": {"role": "assistant", "content": content}}]}).encode()
                self.send_response(200)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(payload)))
                self.end_headers()
                try:
                    self.wfile.write(payload)
                except BrokenPipeError:
                    pass

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.httpd.shutdown()
        self.httpd.server_close()


class RawServer:
    """A TCP server on 127.0.0.1 that sends ``reply`` (raw bytes) to each connection and closes it."""

    def __init__(self, reply: bytes):
        import socket

        self.reply = reply
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(8)
        self.url = f"http://127.0.0.1:{self.sock.getsockname()[1]}/v1"
        self.thread = threading.Thread(target=self._serve, daemon=True)

    def _serve(self):
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            with conn:
                conn.recv(65536)
                conn.sendall(self.reply)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.sock.close()
