"""The download stage against a loopback HTTP server, run through the real engine."""

from __future__ import annotations

import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import requests

from spfactory.core.components import StageCheckError, Task
from spfactory.core.recipe import validate_recipe
from spfactory.core.sample import Reject
from spfactory.photos.download import Download, DownloadParams, FetchError, check_url, fetch_with_retries, opt_out
from spfactory.photos.sources import new_sample
from tests.photos.conftest import BLUE, RED, near, run_build

TIMEOUT_S = 1.0


@dataclass
class Reply:
    status: int = 200
    body: bytes = b""
    content_type: str = "image/jpeg"
    headers: dict = field(default_factory=dict)
    delay_s: float = 0.0
    with_length: bool = True  # False: no Content-Length, the body ends when the connection closes


class Handler(BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"  # keep-alive, as real image hosts do

    def do_GET(self):
        server: Server = self.server
        server.hits[self.path] += 1
        server.agents[self.path] = self.headers["User-Agent"]
        route = server.routes.get(self.path, Reply(404, b"no such file", "text/plain"))
        reply = route(server.hits[self.path]) if callable(route) else route
        time.sleep(reply.delay_s)
        self.send_response(reply.status)
        self.send_header("Content-Type", reply.content_type)
        for name, value in reply.headers.items():
            self.send_header(name, value)
        if reply.with_length:
            self.send_header("Content-Length", str(len(reply.body)))
        else:
            self.send_header("Connection", "close")
            self.close_connection = True
        self.end_headers()
        try:
            self.wfile.write(reply.body)
        except (BrokenPipeError, ConnectionResetError):  # the client gave up (timeouts, size cap)
            pass

    def log_message(self, *args):
        pass


class Server(ThreadingHTTPServer):
    daemon_threads = True
    block_on_close = False

    def handle_error(self, request, client_address):
        pass  # clients that gave up (timeouts, size cap) close their connections early

    def __init__(self, routes: dict):
        super().__init__(("127.0.0.1", 0), Handler)
        self.routes, self.hits, self.agents = routes, Counter(), {}

    def url(self, path: str) -> str:
        return f"http://127.0.0.1:{self.server_address[1]}{path}"


@pytest.fixture(scope="module")
def server(images):
    good = images["good.jpg"]
    routes = {
        **{
            f"/{name}": Reply(body=data, content_type="image/png" if name.endswith("png") else "image/jpeg")
            for name, data in images.items()
        },
        "/missing.jpg": Reply(404, b"not found", "text/plain"),
        "/flaky.jpg": lambda hit: Reply(500, b"oops", "text/plain") if hit == 1 else Reply(body=good),
        "/flaky-again.jpg": lambda hit: Reply(503, b"busy", "text/plain") if hit == 1 else Reply(body=good),
        "/flaky-twice.jpg": lambda hit: Reply(503, b"busy", "text/plain") if hit <= 2 else Reply(body=good),
        **{f"/many/{i}.jpg": Reply(body=good) for i in range(12)},
        "/slow.jpg": Reply(body=good, delay_s=4 * TIMEOUT_S),
        "/loop": Reply(302, b"", "text/plain", {"Location": "/loop"}),
        "/redirect": Reply(301, b"", "text/plain", {"Location": "/good.jpg"}),
        "/to-file": Reply(302, b"", "text/plain", {"Location": "file:///etc/passwd"}),
        "/page.html": Reply(body=b"<html>hello</html>", content_type="text/html; charset=utf-8"),
        "/empty.jpg": Reply(body=b""),
        "/noai.jpg": Reply(body=good, headers={"X-Robots-Tag": "noindex, noai"}),
        "/otherbot.jpg": Reply(body=good, headers={"X-Robots-Tag": "otherbot: noai"}),
        "/big.png": Reply(body=b"\x89PNG" + bytes(300_000), content_type="image/png", with_length=False),
        "/big-listed.png": Reply(body=b"\x89PNG" + bytes(300_000), content_type="image/png"),
    }
    srv = Server(routes)
    thread = threading.Thread(target=srv.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
    thread.start()
    yield srv
    srv.shutdown()
    srv.server_close()


def url_parquet(path, urls: list[str]) -> str:
    captions = [f"a photo of a living room #{i}" for i in range(len(urls))]
    pq.write_table(pa.table({"url": urls, "caption": captions}), path)
    return str(path)


DOWNLOAD = {
    "stage": "download",
    "allow_private_addresses": True,
    "threads": 8,
    "timeout_s": TIMEOUT_S,
    "retries": 0,
    "retry_pass_pause_s": 0.1,
    "max_bytes": 200_000,
    "max_side": 32,
}


def test_download_through_the_engine(server, images, tmp_path):
    paths = [
        "/good.jpg", "/alpha.png", "/exif.jpg", "/cmyk.jpg", "/gray16.png", "/rgb16.png", "/gray.png",
        "/missing.jpg", "/flaky.jpg", "/slow.jpg", "/loop", "/redirect", "/to-file", "/page.html",
        "/empty.jpg", "/truncated.jpg", "/huge.png", "/noai.jpg", "/otherbot.jpg", "/big.png", "/big-listed.png",
        "/good.jpg",  # listed twice: taken once
    ]  # fmt: skip
    source = {
        "kind": "laion_parquet",
        "path": url_parquet(tmp_path / "urls.parquet", [server.url(p) for p in paths]),
        "items_per_task": 100,
        "val_fraction": 0,
    }
    run = run_build(tmp_path / "out", source, [DOWNLOAD])
    url = server.url
    reasons = run.reasons("url")
    truncated = reasons.pop(url("/truncated.jpg"))
    assert truncated.startswith("truncated or corrupt JPEG image: image file is truncated")
    assert reasons == {
        url("/missing.jpg"): "HTTP 404",
        url("/slow.jpg"): f"timed out after {TIMEOUT_S:g} s",
        url("/loop"): "too many redirects (more than 5)",
        url("/to-file"): "unsupported URL scheme 'file' (http and https only)",
        url("/page.html"): "not an image (text/html)",
        url("/empty.jpg"): "empty file (0 bytes)",
        url("/huge.png"): "image has far more than max_pixels (64,000,000) pixels",
        url("/noai.jpg"): "opted out of AI use (X-Robots-Tag: noindex, noai)",
        url("/big.png"): "too large (over max_bytes, 200,000 bytes)",
        url("/big-listed.png"): "too large (300,004 bytes; max_bytes is 200,000)",
    }
    assert all(r["stage"] == "download" for r in run.rejects)
    assert {r["detail"]["transient"] for r in run.rejects if r["detail"]["url"] == url("/slow.jpg")} == {True}
    # the 500 was retried in the retry pass and succeeded; the stalled one had its timeout_s, once
    assert server.hits["/flaky.jpg"] == 2 and server.hits["/slow.jpg"] == 1 and server.hits["/missing.jpg"] == 1

    samples = run.by_uri()
    kept = ["/good.jpg", "/alpha.png", "/exif.jpg", "/cmyk.jpg", "/gray16.png", "/rgb16.png", "/gray.png",
            "/flaky.jpg", "/redirect", "/otherbot.jpg"]  # fmt: skip
    assert sorted(samples) == sorted(url(p) for p in kept)
    assert run.stats["samples"] == len(kept) and run.stats["rejected"] == 11

    good = samples[url("/good.jpg")]
    assert good["meta"]["key"] == new_sample("url", url("/good.jpg")).key
    assert (good["meta"]["width"], good["meta"]["height"]) == (32, 21)  # max_side 32, aspect kept
    assert good["meta"]["extra"]["original_size"] == [48, 32]
    assert good["meta"]["extra"]["download"] == {
        "status": 200,
        "final_url": url("/good.jpg"),
        "bytes": len(images["good.jpg"]),
    }
    assert good["meta"]["extra"]["caption"].startswith("a photo of a living room")
    assert near(good["pixels"][10, 3], RED) and near(good["pixels"][10, 28], BLUE)

    assert samples[url("/redirect")]["meta"]["extra"]["download"]["final_url"] == url("/good.jpg")
    assert server.agents["/good.jpg"].startswith("spfactory/")

    rotated = samples[url("/exif.jpg")]  # stored 40x20 left red / right blue; viewed 20x40, red on top
    assert rotated["meta"]["extra"]["original_size"] == [20, 40]
    assert rotated["pixels"].shape == (32, 16, 3)
    assert near(rotated["pixels"][4, 8], RED) and near(rotated["pixels"][27, 8], BLUE)

    alpha = samples[url("/alpha.png")]["pixels"]  # composited on white
    assert (
        near(alpha[4, 4], (200, 0, 0)) and near(alpha[4, 12], (227, 127, 127)) and near(alpha[4, 20], (255, 255, 255))
    )
    assert near(samples[url("/cmyk.jpg")]["pixels"][8, 8], (255, 0, 0))
    gray16 = samples[url("/gray16.png")]["pixels"]
    assert near(gray16[4, 4], (0, 0, 0), 3) and near(gray16[4, 12], (128, 128, 128), 3)
    assert near(gray16[4, 20], (255, 255, 255), 3)
    assert near(samples[url("/rgb16.png")]["pixels"][1, 1], (128, 0, 255), 3)
    assert near(samples[url("/gray.png")]["pixels"][4, 4], (100, 100, 100), 3)


def stage(**params) -> Download:
    recipe = validate_recipe(
        {
            "name": "t",
            "output": "unused",
            "categories": ["vase"],
            "source": {"kind": "laion_parquet", "path": "unused.parquet"},
            "stages": [{"stage": "download", **params}],
        }
    )
    download = Download(recipe.stages[0], recipe)
    download.setup()
    return download


def test_each_image_is_handed_on_as_it_arrives_and_a_stalled_url_costs_one_timeout(server):
    # twice the module's timeout: the flaky URL's three tries must all fit inside the stall, also on a loaded CPU
    timeout = 2 * TIMEOUT_S
    download = stage(
        allow_private_addresses=True, threads=4, timeout_s=timeout, retries=1, backoff_s=0.05, retry_pass_pause_s=0.1
    )
    paths = ["/slow.jpg", *(f"/many/{i}.jpg" for i in range(12)), "/flaky-twice.jpg"]
    before = {p: server.hits[p] for p in paths}
    start, arrivals = time.perf_counter(), []  # (url, outcome, seconds since the start)
    for outcome in download.process([new_sample("url", server.url(p)) for p in paths], Task("t", "train", [])):
        url = outcome.detail["url"] if isinstance(outcome, Reject) else outcome.meta["source"]["uri"]
        arrivals.append((url, outcome, time.perf_counter() - start))
    *rest, (last_url, stalled, stalled_at) = arrivals
    assert last_url == server.url("/slow.jpg") and stalled.reason == f"timed out after {timeout:g} s"
    assert stalled.detail["transient"] and server.hits["/slow.jpg"] - before["/slow.jpg"] == 1  # not tried again
    assert timeout <= stalled_at < 1.8 * timeout  # one timeout_s, not (1 + retries) x 2 of them
    # the rest came through meanwhile: at once, or after an immediate retry (503) and the retry pass (503 again)
    assert sorted(url for url, _, _ in rest) == sorted(server.url(p) for p in paths[1:])
    assert not any(isinstance(outcome, Reject) for _, outcome, _ in rest)
    assert server.hits["/flaky-twice.jpg"] - before["/flaky-twice.jpg"] == 3


def test_at_most_two_windows_of_threads_are_out_at_once(server):
    download = stage(allow_private_addresses=True, threads=2, timeout_s=TIMEOUT_S)
    paths = [f"/many/{i}.jpg" for i in range(12)]
    before = sum(server.hits[p] for p in paths)
    outcomes = download.process([new_sample("url", server.url(p)) for p in paths], Task("t", "train", []))
    first = next(outcomes)
    time.sleep(0.3)  # a slow stage after this one: fetching stops at 2 x threads images not yet taken
    assert sum(server.hits[p] for p in paths) - before == 4
    assert len([first, *outcomes]) == 12 and sum(server.hits[p] for p in paths) - before == 12


def test_loopback_is_refused_unless_allowed(server):
    before = server.hits["/gray.png"]
    sample = new_sample("url", server.url("/gray.png"))
    [reject] = stage(retry_pass=False).process([sample], Task("train-000000", "train", []))
    assert reject.reason == "loopback address 127.0.0.1 refused (allow it with allow_private_addresses: true)"
    assert server.hits["/gray.png"] == before  # no request was made


def test_immediate_retries_back_off_and_succeed(server):
    params = DownloadParams(allow_private_addresses=True, retries=1, backoff_s=0.05, timeout_s=2)
    start = time.perf_counter()
    fetched = fetch_with_retries(requests.Session(), server.url("/flaky-again.jpg"), params)
    assert fetched.status == 200 and server.hits["/flaky-again.jpg"] == 2
    assert time.perf_counter() - start >= 0.05
    no_retry = DownloadParams(allow_private_addresses=True, retries=0)
    with pytest.raises(FetchError, match="^HTTP 404$") as error:
        fetch_with_retries(requests.Session(), server.url("/missing.jpg"), no_retry)
    assert not error.value.transient


def test_a_refused_connection_is_transient_and_says_so():
    params = DownloadParams(allow_private_addresses=True, retries=0)
    with pytest.raises(FetchError) as error:
        fetch_with_retries(requests.Session(), "http://127.0.0.1:9/x.jpg", params)  # port 9: nothing listens
    assert error.value.reason == "connection failed: Connection refused" and error.value.transient
    with pytest.raises(FetchError) as error:
        fetch_with_retries(requests.Session(), "http://no-such-host.invalid/x.jpg", params)
    assert error.value.reason == "cannot resolve host: Name or service not known" and not error.value.transient
    strict = DownloadParams(retries=0)
    with pytest.raises(FetchError, match="^cannot resolve host no-such-host.invalid: "):
        fetch_with_retries(requests.Session(), "http://no-such-host.invalid/x.jpg", strict)


@pytest.mark.parametrize(
    "values, refused",
    [
        (["noai"], "noai"),
        (["noindex, NoImageAI"], "noindex, NoImageAI"),
        (["spfactory: noai"], "spfactory: noai"),
        (["otherbot: noai"], None),
        (["noindex", "otherbot: noai, noimageai"], None),
        (["noindex, nofollow"], None),
        ([], None),
    ],
)
def test_opt_out_directives(values, refused):
    assert opt_out(values) == refused


def test_download_refuses_local_sources():
    recipe = validate_recipe(
        {
            "name": "t",
            "output": "unused",
            "categories": ["vase"],
            "source": {"kind": "image_folder", "root": "."},
            "stages": [{"stage": "download"}],
        }
    )
    with pytest.raises(StageCheckError, match="use the `load` stage"):
        Download(recipe.stages[0], recipe).check()


def test_private_addresses_of_every_kind_are_refused():
    for url, kind in [
        ("http://10.0.0.1/a.jpg", "private address 10.0.0.1"),
        ("http://192.168.1.20/a.jpg", "private address 192.168.1.20"),
        ("http://169.254.169.254/latest/meta-data", "link-local address 169.254.169.254"),
        ("http://[::1]/a.jpg", "loopback address ::1"),
        ("http://[::ffff:127.0.0.1]/a.jpg", "loopback address 127.0.0.1"),
        ("http://localhost/a.jpg", "loopback address"),
    ]:
        with pytest.raises(FetchError, match=f"^{kind}"):
            check_url(url, allow_private=False)
    check_url("http://10.0.0.1/a.jpg", allow_private=True)  # allowed: no error
