"""The `download` stage: fetches the image URLs of a URL source (`laion_parquet`) into pixels.

Per batch, a thread pool fetches the URLs concurrently. Each fetch follows redirects itself
(so every hop is checked), refuses non-http(s) URLs and, unless allowed, hosts that resolve to
loopback, private or link-local addresses (SSRF: a URL list must not reach your own network),
honours X-Robots-Tag noai / noimageai opt-outs, checks the content type, stops reading past
`max_bytes` or the time limit, and decodes the body with spfactory.vision.images. Transient
failures (timeouts, connection errors, HTTP 429 and 5xx) are retried with exponential
backoff, and once more at the end of the batch after a pause. Every failure is a `Reject`
with a precise reason ("HTTP 404", "timed out after 10 s", "not an image (text/html)", ...).

Known limit: the address check resolves the host before requests does, so a DNS server that
answers differently the second time (DNS rebinding) could still point a request inward."""

from __future__ import annotations

import ipaddress
import re
import socket
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import TYPE_CHECKING
from urllib.parse import urljoin, urlsplit

from pydantic import Field

import spfactory
from spfactory.core import registry
from spfactory.core.components import Resources, Stage, StageCheckError, Task
from spfactory.core.registry import register
from spfactory.core.sample import Reject, Sample
from spfactory.photos.sources import UrlSource
from spfactory.vision.images import ImageError, ImageParams, decode_image, set_image

if TYPE_CHECKING:  # requests is imported where it is used: loading the components should stay fast
    import requests

USER_AGENT_TOKEN = "spfactory"  # X-Robots-Tag lines addressed to this agent apply to us
OPT_OUT_DIRECTIVES = frozenset({"noai", "noimageai"})
REDIRECTS = frozenset({301, 302, 303, 307, 308})
GENERIC_TYPES = frozenset({"", "application/octet-stream", "binary/octet-stream"})  # decoding decides
CHUNK_BYTES = 65536
# not a recipe default: the recipe hash (and so resuming) must not change with the version
DEFAULT_USER_AGENT = (
    f"{USER_AGENT_TOKEN}/{spfactory.__version__} (Semantic Placement dataset builder; honours X-Robots-Tag noai)"
)


class DownloadParams(ImageParams):
    threads: int = Field(32, ge=1, le=1024, description="URLs fetched at the same time")
    batch_size: int = Field(
        256,
        ge=1,
        description="URLs handed to the threads together (a batch waits for its slowest URL; the retry pass runs per batch)",
    )
    timeout_s: float = Field(10.0, gt=0, description="time limit for one attempt: connecting, headers and body")
    retries: int = Field(1, ge=0, description="immediate further attempts after a transient failure")
    backoff_s: float = Field(0.5, ge=0, description="wait before the first immediate retry; doubles each time")
    retry_pass: bool = Field(True, description="retry transient failures once more at the end of each batch")
    retry_pass_pause_s: float = Field(1.0, ge=0, description="pause before that retry pass")
    max_bytes: int = Field(20_000_000, ge=1, description="refuse bodies larger than this (reading stops there)")
    max_redirects: int = Field(5, ge=0, description="redirects followed before giving up")
    respect_opt_outs: bool = Field(True, description="skip images whose X-Robots-Tag says noai or noimageai")
    allow_private_addresses: bool = Field(
        False, description="allow hosts that resolve to loopback, private or link-local addresses"
    )
    user_agent: str | None = Field(
        None, description="User-Agent header; default spfactory/<version> (+ a note that it honours noai)"
    )


class FetchError(Exception):
    """A URL that gave no usable image; `transient` failures may succeed when tried again."""

    def __init__(self, reason: str, transient: bool = False):
        super().__init__(reason)
        self.reason, self.transient = reason, transient


@dataclass
class Fetched:
    body: bytes
    status: int
    final_url: str


def fetch(session: requests.Session, url: str, params: DownloadParams) -> Fetched:
    """One attempt at `url`: redirects followed by hand so every hop is checked."""
    import requests

    deadline = time.monotonic() + params.timeout_s
    for _ in range(params.max_redirects + 1):
        check_url(url, params.allow_private_addresses)
        try:
            response = session.get(url, stream=True, allow_redirects=False, timeout=_left(deadline, params))
        except requests.RequestException as error:
            raise _failure(error, params) from None
        with response:
            if response.status_code in REDIRECTS and response.headers.get("Location"):
                url = urljoin(url, response.headers["Location"])
                continue
            return Fetched(_body(response, deadline, params), response.status_code, url)
    raise FetchError(f"too many redirects (more than {params.max_redirects})")


def fetch_with_retries(session: requests.Session, url: str, params: DownloadParams) -> Fetched:
    """`fetch`, tried again after transient failures, waiting backoff_s, 2 * backoff_s, ..."""
    for attempt in range(params.retries):
        try:
            return fetch(session, url, params)
        except FetchError as error:
            if not error.transient:
                raise
        time.sleep(params.backoff_s * 2**attempt)
    return fetch(session, url, params)


def check_url(url: str, allow_private: bool) -> None:
    """Refuse what is not http(s), and (unless allowed) hosts with a non-public address."""
    try:
        parts = urlsplit(url)
        port = parts.port or (443 if parts.scheme == "https" else 80)
    except ValueError as error:
        raise FetchError(f"invalid URL: {error}") from None
    if parts.scheme not in ("http", "https"):
        raise FetchError(f"unsupported URL scheme {parts.scheme!r} (http and https only)")
    if not parts.hostname:
        raise FetchError("invalid URL: no host")
    if allow_private:
        return
    try:
        infos = socket.getaddrinfo(parts.hostname, port, type=socket.SOCK_STREAM)
    except (socket.gaierror, UnicodeError) as error:
        raise FetchError(f"cannot resolve host {parts.hostname}: {getattr(error, 'strerror', None) or error}") from None
    for info in infos:  # every address: the connection may use any of them
        address = ipaddress.ip_address(info[4][0].split("%")[0])  # drop an IPv6 zone
        if isinstance(address, ipaddress.IPv6Address) and address.ipv4_mapped:
            address = address.ipv4_mapped
        if not address.is_global or address.is_multicast:
            raise FetchError(
                f"{_address_kind(address)} address {address} refused (allow it with allow_private_addresses: true)"
            )


def _address_kind(address: ipaddress.IPv4Address | ipaddress.IPv6Address) -> str:
    for kind in ("loopback", "link_local", "private", "multicast"):
        if getattr(address, f"is_{kind}"):
            return kind.replace("_", "-")
    return "non-public"


def opt_out(values: list[str]) -> str | None:
    """The X-Robots-Tag value forbidding AI use to everyone or to us, if any (img2dataset's reading:
    "noai, noimageai" applies to all agents, "otherbot: noai" only to otherbot)."""
    for value in values:
        agent, directives = value.split(":", 1) if ":" in value else ("", value)
        if agent.strip().lower() not in ("", USER_AGENT_TOKEN):
            continue
        if OPT_OUT_DIRECTIVES & {d.strip().lower() for d in directives.split(",")}:
            return value.strip()
    return None


def _body(response: requests.Response, deadline: float, params: DownloadParams) -> bytes:
    import requests

    status = response.status_code
    if not 200 <= status < 300:
        raise FetchError(f"HTTP {status}", transient=status == 429 or status >= 500)
    if params.respect_opt_outs:
        value = opt_out(response.raw.headers.getlist("X-Robots-Tag"))  # each header line on its own
        if value is not None:
            raise FetchError(f"opted out of AI use (X-Robots-Tag: {value})")
    media = response.headers.get("Content-Type", "").split(";")[0].strip().lower()
    if not media.startswith("image/") and media not in GENERIC_TYPES:
        raise FetchError(f"not an image ({media})")
    listed = response.headers.get("Content-Length", "")
    if listed.isdigit() and int(listed) > params.max_bytes:
        raise FetchError(f"too large ({int(listed):,} bytes; max_bytes is {params.max_bytes:,})")
    chunks, size = [], 0
    try:
        for chunk in response.iter_content(CHUNK_BYTES):
            size += len(chunk)
            if size > params.max_bytes:
                raise FetchError(f"too large (over max_bytes, {params.max_bytes:,} bytes)")
            if time.monotonic() > deadline:  # a server trickling bytes never trips the socket timeout
                raise _timed_out(params)
            chunks.append(chunk)
    except requests.RequestException as error:
        raise _failure(error, params) from None
    return b"".join(chunks)


def _left(deadline: float, params: DownloadParams) -> float:
    left = deadline - time.monotonic()
    if left <= 0:
        raise _timed_out(params)
    return left


def _timed_out(params: DownloadParams) -> FetchError:
    return FetchError(f"timed out after {params.timeout_s:g} s", transient=True)


def _failure(error: requests.RequestException, params: DownloadParams) -> FetchError:
    import requests

    text = str(error)
    if isinstance(error, requests.Timeout) or "timed out" in text:  # body reads wrap timeouts in ConnectionError
        return _timed_out(params)
    cause = re.search(r"\[Errno -?\d+\] ([^'\")]+)", text)
    detail = cause.group(1).strip() if cause else f"{type(error).__name__}: {text[:200]}"
    if "Failed to resolve" in text:  # a name that does not resolve will not resolve on a retry either
        return FetchError(f"cannot resolve host: {detail}")
    if isinstance(error, requests.exceptions.SSLError):
        return FetchError(f"TLS error: {detail}")
    if isinstance(error, requests.ConnectionError | requests.exceptions.ChunkedEncodingError):
        return FetchError(f"connection failed: {detail}", transient=True)
    return FetchError(f"request failed: {detail}")


@register("stage")
class Download(Stage):
    """Fetches each item's URL concurrently, checks and decodes it into files["orig.jpg"];
    records meta["extra"]["download"] = {status, final_url, bytes} and the original size."""

    name = "download"
    Params = DownloadParams

    def __init__(self, params: DownloadParams, recipe):
        super().__init__(params, recipe)
        self.resources = Resources(cpus=1, batch_size=params.batch_size)

    def check(self) -> None:
        kind = self.recipe.source.kind
        if not issubclass(registry.lookup("source", kind), UrlSource):
            raise StageCheckError(f"stage download fetches URLs, but source {kind!r} lists none: use the `load` stage")

    def setup(self) -> None:
        self._pool = ThreadPoolExecutor(self.params.threads, thread_name_prefix="download")
        self._sessions = threading.local()  # one keep-alive session per thread

    def process(self, batch: list[Sample], task: Task) -> Iterator[Sample | Reject]:
        outcomes = list(self._pool.map(self._attempt, batch))
        again = [i for i, outcome in enumerate(outcomes) if isinstance(outcome, FetchError) and outcome.transient]
        if again and self.params.retry_pass:
            time.sleep(self.params.retry_pass_pause_s)  # give a busy or flaky server a moment
            for i, outcome in zip(again, self._pool.map(self._attempt, [batch[i] for i in again])):
                outcomes[i] = outcome
        for sample, outcome in zip(batch, outcomes):
            if isinstance(outcome, FetchError):
                url = sample.meta["source"]["uri"]
                yield Reject(sample.key, outcome.reason, {"url": url, "transient": outcome.transient})
            else:
                yield outcome

    def _attempt(self, sample: Sample) -> Sample | FetchError:
        try:
            fetched = fetch_with_retries(self._session(), sample.meta["source"]["uri"], self.params)
            image = decode_image(fetched.body, self.params)
        except FetchError as error:
            return error
        except ImageError as error:
            return FetchError(error.reason)
        set_image(sample, image)
        sample.meta["extra"]["download"] = {
            "status": fetched.status,
            "final_url": fetched.final_url,
            "bytes": len(fetched.body),
        }
        return sample

    def _session(self) -> requests.Session:
        session = getattr(self._sessions, "session", None)
        if session is None:
            import requests

            session = self._sessions.session = requests.Session()
            session.headers["User-Agent"] = self.params.user_agent or DEFAULT_USER_AGENT
        return session
