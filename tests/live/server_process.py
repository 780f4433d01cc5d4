"""Run ``sartrust serve`` as a real subprocess (uvicorn) on a free loopback port."""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import select
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[2]


@contextlib.contextmanager
def notify_socket() -> Iterator[tuple[str, socket.socket]]:
    """A ``NOTIFY_SOCKET`` for one server (``app/live/hosting/readiness.py``): its address for the
    server's environment (Linux's abstract namespace: no file to clean up) and the socket."""
    name = f"sartrust-test-{secrets.token_hex(8)}"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind("\0" + name)
    try:
        yield "@" + name, sock
    finally:
        sock.close()


def wait_ready(
    sock: socket.socket, proc: subprocess.Popen, timeout: float, log: Path, count: int = 1
) -> None:
    """Block until the server on ``sock`` says ``READY=1`` (it listens) — ``count`` times: the
    workers of ``--workers N`` each say it —, exits, or ``timeout`` passes: one wait on the
    socket and the process (its pidfd), nothing polled."""
    pidfd = os.pidfd_open(proc.pid)
    try:
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            readable, _, _ = select.select([sock, pidfd], [], [], left)
            if sock in readable:
                if b"READY=1" in sock.recv(4096).split(b"\n"):
                    count -= 1
                if count == 0:
                    return
            elif pidfd in readable:
                proc.wait()
                raise RuntimeError(f"server exited ({proc.returncode}): {log.read_text()[-2000:]}")
    finally:
        os.close(pidfd)
    raise TimeoutError(f"server not ready after {timeout} s: {log.read_text()[-2000:]}")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def consecutive_free_ports(n: int) -> int:
    """The first of ``n`` consecutive free loopback ports (``sartrust serve --workers n``)."""
    for _ in range(50):
        first = free_port()
        try:
            for port in range(first + 1, first + n):
                with socket.socket() as s:
                    s.bind(("127.0.0.1", port))
            return first
        except OSError:
            continue
    raise RuntimeError(f"no {n} consecutive free ports")


class _NoRedirect(urllib.request.HTTPRedirectHandler):
    def redirect_request(self, *args: Any, **kwargs: Any) -> None:
        return None


class ServerProcess:
    def __init__(
        self,
        db_url: str,
        log_path: Path,
        *args: str,
        env: dict | None = None,
        process_group: bool = False,
        checkout: Path | None = None,
        launcher: tuple[str, ...] = (),
    ) -> None:
        self.db_url = db_url
        #: run the server of another checkout (its own ``.venv``): a benchmark's reference
        self.checkout = checkout or REPO
        self.python = str(self.checkout / ".venv/bin/python") if checkout else sys.executable
        #: arguments between the interpreter and ``-m app.cli`` (``-m cProfile -o FILE``)
        self.launcher = launcher
        #: start the server in a process group of its own (its children join it), as systemd
        #: does: :meth:`signal_group` then reaches them all
        self.process_group = process_group
        self.port = free_port()
        self.base = f"http://127.0.0.1:{self.port}"
        self.ws_base = f"ws://127.0.0.1:{self.port}"
        self.log_path = log_path
        self.args = args
        self.env = {**os.environ, **(env or {})}
        self.proc: subprocess.Popen | None = None
        self._opener = urllib.request.build_opener()
        self._csrf: str | None = None
        #: seconds an HTTP call may take (a benchmark's saturated server answers slowly)
        self.http_timeout = 10.0

    def start(self, timeout: float = 60.0) -> ServerProcess:
        cmd = [
            self.python, *self.launcher, "-m", "app.cli", "serve", "--db", self.db_url,
            "--port", str(self.port), "--log-level", "warning", *self.args,
        ]  # fmt: skip
        with notify_socket() as (address, sock):
            with open(self.log_path, "ab") as log:  # the child keeps its own descriptor
                self.proc = subprocess.Popen(
                    cmd,
                    cwd=self.checkout,
                    stdout=log,
                    stderr=log,
                    env={**self.env, "NOTIFY_SOCKET": address},
                    process_group=0 if self.process_group else None,
                )
            try:
                wait_ready(sock, self.proc, timeout, self.log_path)
            except TimeoutError:
                kill_tree(self.proc)  # a server that never got ready must not outlive the test
                raise
        return self

    def get(self, path: str) -> Any:
        with self._opener.open(self.base + path, timeout=self.http_timeout) as r:
            return json.loads(r.read())

    def post(self, path: str) -> Any:
        headers = {"X-CSRF-Token": self._csrf} if self._csrf else {}
        req = urllib.request.Request(self.base + path, method="POST", data=b"", headers=headers)
        with self._opener.open(req, timeout=self.http_timeout) as r:
            return json.loads(r.read())

    def add_experimenter(self, email: str, password: str) -> None:
        """An experimenter account on this server's database (``sartrust admin add``)."""
        subprocess.run(
            [self.python, "-m", "app.cli", "admin", "--db", self.db_url, "add", email,
             "--password-stdin"],
            input=password + "\n", text=True, check=True, cwd=self.checkout, env=self.env,
            stdout=subprocess.DEVNULL,
        )  # fmt: skip

    def login(self, email: str, password: str) -> None:
        """Log in: later get/post carry the console cookie (and the CSRF token on posts)."""
        import http.cookiejar
        import re
        import urllib.parse

        jar = http.cookiejar.CookieJar()
        self._opener = urllib.request.build_opener(urllib.request.HTTPCookieProcessor(jar))
        csrf = re.compile(r'name="csrf_token" value="([^"]+)"')
        with self._opener.open(self.base + "/login", timeout=10) as r:
            token = csrf.search(r.read().decode()).group(1)
        form = {"email": email, "password": password, "csrf_token": token}
        data = urllib.parse.urlencode(form).encode()
        with self._opener.open(self.base + "/login", data=data, timeout=30) as r:
            page = r.read().decode()  # the console, after the redirect
        found = csrf.search(page)
        if found is None:
            raise RuntimeError("login failed")
        self._csrf = found.group(1)

    def new_trial(self, seed: int) -> str:
        return demo_trial(self.base, seed)

    def kill(self) -> None:
        """SIGKILL: no shutdown handler runs."""
        assert self.proc is not None
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(10)

    def signal_group(self, signum: int) -> None:
        """Send ``signum`` to the server's whole process group (``process_group=True``)."""
        assert self.proc is not None and self.process_group
        os.killpg(self.proc.pid, signum)

    def stop(self) -> None:
        terminate(self.proc)


def demo_trial(base: str, seed: int) -> str:
    """A new demo trial's token (``/play?seed=`` redirects to its page)."""
    try:
        urllib.request.build_opener(_NoRedirect).open(f"{base}/play?seed={seed}")
    except urllib.error.HTTPError as exc:
        assert exc.code == 303, exc.code
        return exc.headers["location"].rsplit("/", 1)[1]
    raise AssertionError("no redirect from /play")


def terminate(proc: subprocess.Popen | None) -> None:
    """SIGTERM ``proc`` if it runs and wait for it; SIGKILL it after 10 s."""
    if proc is not None and proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


def kill_tree(proc: subprocess.Popen) -> None:
    """SIGKILL a server and the children it started (its writer and fit processes)."""
    import psutil

    try:
        children = psutil.Process(proc.pid).children(recursive=True)
    except psutil.NoSuchProcess:
        children = []
    proc.send_signal(signal.SIGKILL)
    proc.wait(10)
    for child in children:
        with contextlib.suppress(psutil.NoSuchProcess):
            child.kill()
    psutil.wait_procs(children, timeout=10)


HAPROXY = "/usr/sbin/haproxy"


class ProxyProcess:
    """HAProxy with the shipped configuration (``app.live.hosting.proxy``) in front of ``workers``."""

    def __init__(self, workers: list[str], log_path: Path, *, inter: str = "300ms") -> None:
        self.port = free_port()
        self.base = f"http://127.0.0.1:{self.port}"
        self.ws_base = f"ws://127.0.0.1:{self.port}"
        self.workers = workers
        self.inter = inter
        self.log_path = log_path
        self.config_path = log_path.with_suffix(".cfg")
        self.proc: subprocess.Popen | None = None

    @staticmethod
    def available() -> bool:
        return Path(HAPROXY).exists()

    def start(self, timeout: float = 20.0) -> ProxyProcess:
        from app.live.hosting.proxy import haproxy_config

        text = haproxy_config(
            self.workers,
            bind=f"127.0.0.1:{self.port}",
            inter=self.inter,
            errors=str(REPO / "deploy" / "errors"),
        )
        self.config_path.write_text(text)
        with open(self.log_path, "ab") as log:
            self.proc = subprocess.Popen(
                [HAPROXY, "-db", "-f", str(self.config_path)], stdout=log, stderr=log
            )
        # ready means its health check has found a worker up: that is HAProxy's own polling of
        # the workers (every `inter`), so there is no one event to wait on; ask every 0.1 s
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"haproxy exited: {self.log_path.read_text()[-2000:]}")
            try:
                with urllib.request.urlopen(self.base + "/api/health/ready", timeout=5) as r:
                    if r.status == 200:
                        return self
            except (urllib.error.URLError, ConnectionError, OSError):
                pass
            time.sleep(0.1)
        raise TimeoutError(f"haproxy did not start: {self.log_path.read_text()[-2000:]}")

    def get(self, path: str) -> Any:
        with urllib.request.urlopen(self.base + path, timeout=10) as r:
            return json.loads(r.read())

    def new_trial(self, seed: int) -> str:
        return demo_trial(self.base, seed)

    def stop(self) -> None:
        terminate(self.proc)
