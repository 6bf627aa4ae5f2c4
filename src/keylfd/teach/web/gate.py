"""A token gate in front of a loopback viser server, for serving the teaching UI beyond 127.0.0.1.

viser 1.1.1 has no authentication hook: its HTTP handler (which serves the
client page) is a closure inside ``WebsockServer`` and its connect callbacks
see no request.  So when the UI is served on another address, viser listens
on 127.0.0.1 only, on a port of its own, and this gate listens on the public
address and forwards to it:

* an HTTP request (the page and its assets) is answered only when it carries
  the token, as ``?token=...`` in the URL or as the cookie this gate sets on
  the first such answer (``HttpOnly; SameSite=Strict``): anything else gets
  ``403 Forbidden`` and never reaches viser;
* a websocket upgrade (the viser client's connection) is accepted only with
  the same cookie or ``?token=``; it is then relayed message by message to a
  websocket opened on the loopback viser server with the same subprotocol
  (viser's version check).

Tokens are compared with :func:`hmac.compare_digest`.  The gate runs on the
``websockets`` library that viser itself is built on (a dependency of viser),
in a daemon thread with its own event loop.  The gate sends ``upstream_headers``
with every request it forwards: :mod:`keylfd.teach.web.serve` gives it a
per-run secret that viser's loopback port requires, so other accounts on the
same host cannot reach the page around the token either.
"""

from __future__ import annotations

import asyncio
import hmac
import http.client
import http.cookies
import ipaddress
import re
import secrets
import threading
import urllib.parse
from typing import Any

import websockets
from websockets.asyncio.client import connect
from websockets.asyncio.server import ServerConnection, serve
from websockets.datastructures import Headers
from websockets.http11 import Request, Response

from keylfd.errors import CommandError

COOKIE = "keylfd_token"
_TOKEN = re.compile(r"[A-Za-z0-9_-]{8,}")
#: viser sends meshes and point clouds as single messages (its own limit is 50 MB).
MAX_MESSAGE = 50 * 1024 * 1024
_PASSED_HEADERS = ("Content-Type", "Content-Encoding", "Cache-Control")


def check_host(host: str, allow_remote: bool, token: str | None) -> str | None:
    """The token to require for serving on ``host``: None for 127.0.0.1, else ``token`` or a random one.

    Raises CommandError for another host without ``allow_remote``, or a host that is no IP address.
    """
    if host == "127.0.0.1":
        return None
    if not allow_remote:
        raise CommandError(f"serving the teaching UI on {host} needs --allow-remote (and then a token); "
                           "the default address is 127.0.0.1")
    try:
        ipaddress.ip_address(host)
    except ValueError:
        raise CommandError(f"--host must be an IP address, got {host!r}") from None
    if token is not None and not _TOKEN.fullmatch(token):
        raise CommandError("--token: use 8 or more letters, digits, '-' or '_' "
                           "(it goes into URLs and a cookie)")
    return token or secrets.token_urlsafe(18)


def request_token(request: Request) -> tuple[str | None, bool]:
    """The token a request presents and whether it came in the URL (else the cookie); (None, False) if
    none."""
    query = urllib.parse.parse_qs(urllib.parse.urlsplit(request.path).query)
    if query.get("token"):
        return query["token"][0], True
    jar = http.cookies.SimpleCookie()
    try:
        jar.load(request.headers.get("Cookie", ""))
    except http.cookies.CookieError:
        return None, False
    return (jar[COOKIE].value, False) if COOKIE in jar else (None, False)


class TokenGate:
    """Forward HTTP and websocket traffic from ``host:port`` to a loopback server, given the token.

    Parameters
    ----------
    host, port : str, int
        Address to listen on (port 0: any free port; see :attr:`port` after :meth:`start`).
    target_port : int
        Port of the viser server on 127.0.0.1.
    token : str
        The secret a client must present.
    upstream_headers : dict, optional
        Headers added to every request forwarded to the loopback server.
    """

    def __init__(self, host: str, port: int, target_port: int, token: str,
                 upstream_headers: dict[str, str] | None = None):
        if not token:
            raise CommandError("the web UI's token must not be empty")
        self.host, self.port, self.target_port, self.token = host, int(port), int(target_port), token
        self.upstream_headers = dict(upstream_headers or {})
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        self.refused_ = 0

    def _valid(self, token: str | None) -> bool:
        return token is not None and hmac.compare_digest(token.encode(), self.token.encode())

    # -- HTTP -----------------------------------------------------------------------------
    def _fetch(self, path: str, headers: Headers) -> tuple[int, str, list[tuple[str, str]], bytes]:
        conn = http.client.HTTPConnection("127.0.0.1", self.target_port, timeout=30)
        try:
            enc = headers.get("Accept-Encoding")
            conn.request("GET", path,
                         headers={**({"Accept-Encoding": enc} if enc else {}), **self.upstream_headers})
            resp = conn.getresponse()
            return resp.status, resp.reason, resp.getheaders(), resp.read()
        finally:
            conn.close()

    async def _process_request(self, connection: ServerConnection, request: Request) -> Response | None:
        token, in_url = request_token(request)
        if not self._valid(token):
            self.refused_ += 1
            return connection.respond(403,
                                      "Forbidden: this keylfd teaching UI needs its token (?token=...)\n")
        if request.headers.get("Upgrade", "").lower() == "websocket":
            return None
        # Pass the path on without the token, so it never reaches viser or its logs.
        parts = urllib.parse.urlsplit(request.path)
        query = urllib.parse.urlencode([(k, v) for k, v in urllib.parse.parse_qsl(parts.query)
                                        if k != "token"])
        path = parts.path + (f"?{query}" if query else "")
        status, reason, upstream, body = await asyncio.to_thread(self._fetch, path, request.headers)
        headers = Headers()
        for k, v in upstream:
            if k.title() in _PASSED_HEADERS:
                headers[k] = v
        headers["Content-Length"] = str(len(body))
        if in_url:
            headers["Set-Cookie"] = f"{COOKIE}={self.token}; HttpOnly; SameSite=Strict; Path=/"
        return Response(status, reason, headers, body)

    # -- websocket relay -------------------------------------------------------------------
    async def _relay(self, client: ServerConnection) -> None:
        protocols = [client.subprotocol] if client.subprotocol else None
        async with connect(f"ws://127.0.0.1:{self.target_port}/", subprotocols=protocols, compression=None,
                           max_size=MAX_MESSAGE, open_timeout=30,
                           additional_headers=self.upstream_headers or None) as upstream:

            async def pump(src: Any, dst: Any) -> None:
                async for message in src:
                    await dst.send(message)

            tasks = [asyncio.create_task(pump(client, upstream)), asyncio.create_task(pump(upstream, client))]
            try:
                await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
            finally:
                for t in tasks:
                    t.cancel()
                await asyncio.gather(*tasks, return_exceptions=True)

    async def _handler(self, client: ServerConnection) -> None:
        try:
            await self._relay(client)
        except (websockets.exceptions.ConnectionClosed, OSError):
            pass  # either side went away; the other is closed by leaving the context

    # -- lifecycle -------------------------------------------------------------------------
    def _run(self, ready: threading.Event) -> None:
        loop = asyncio.new_event_loop()
        self._loop = loop

        async def main() -> None:
            self._stop = asyncio.Event()
            try:
                async with serve(self._handler, self.host, self.port, process_request=self._process_request,
                                 select_subprotocol=lambda _c, offered: next(iter(offered), None),
                                 compression=None, max_size=MAX_MESSAGE) as server:
                    self.port = server.sockets[0].getsockname()[1]
                    ready.set()
                    await self._stop.wait()
            except OSError as err:
                self._error = err
                ready.set()

        try:
            loop.run_until_complete(main())
        finally:
            loop.close()

    def start(self) -> None:
        """Listen in a daemon thread; raises CommandError when the address cannot be bound."""
        ready = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(ready,), daemon=True, name="keylfd-web-gate")
        self._thread.start()
        ready.wait(30)
        if self._error is not None:
            raise CommandError(f"cannot serve on {self.host}:{self.port}: {self._error}")

    def stop(self) -> None:
        if self._loop is not None and self._stop is not None and not self._loop.is_closed():
            self._loop.call_soon_threadsafe(self._stop.set)
        if self._thread is not None:
            self._thread.join(timeout=5)
