"""Hostile peers of the policy protocol: frames that used to kill the reference server, slow and
silent clients, trickling and lying servers, and a bounded fuzz of the frame parser.

Every case has small timeouts (server idle timeout 1 s, client timeout 1 s) so the file runs in
a few seconds.
"""

from __future__ import annotations

import contextlib
import json
import socket
import threading
import time
import tracemalloc
from collections.abc import Callable, Iterator

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dexbench.policies.protocol import (
    MAX_ARRAY_BYTES,
    MAX_DEPTH,
    MAX_HEADER_BYTES,
    MAX_INT_CHARS,
    MAX_NDIM,
    ProtocolError,
    decode_message,
    encode_message,
    recv_message,
    task_info_to_wire,
)
from dexbench.policies.remote import (
    PolicyServerError,
    PolicyServerProtocolError,
    RemotePolicy,
)
from dexbench.policies.server import PolicyServer

IDLE_S = 1.0  # the test servers' idle timeout


def _frame(header: bytes | str, payload: bytes = b"") -> bytes:
    data = header.encode() if isinstance(header, str) else header
    return len(data).to_bytes(4, "big") + data + payload


def _act(shape: list, dtype: str = "<f4", payload: bytes = b"") -> bytes:
    spec = {"name": "obs", "dtype": dtype, "shape": shape}
    return _frame(json.dumps({"type": "act", "arrays": [spec]}), payload)


HELLO = encode_message({"type": "hello", "protocol": 1})

# (id, frame, what the refusal says): each is refused by the parser, and by a server with an
# error reply, after which that connection closes and the server serves the next client.
CORPUS = [
    ("zero-by-2**100", _act([0, 2**100]), "integer"),
    ("2**63-by-zero", _act([2**63, 0]), "shape"),
    ("65-dims", _act([1] * 65), f"at most {MAX_NDIM}"),
    ("5000-digit-int", _frame('{"type": "act", "n": ' + "7" * 5000 + "}"), "5000-character integer"),
    ("100k-deep", _frame('{"type": "act", "x": ' + "[" * 100_000 + "]" * 100_000 + "}"),
     f"deeper than {MAX_DEPTH}"),
    ("nan-literal", _frame('{"type": "act", "x": NaN}'), "NaN"),
    ("infinity-literal", _frame('{"type": "act", "x": -Infinity}'), "Infinity"),
    ("overflowing-float", _frame('{"type": "act", "x": 1e999}'), "finite float"),
    ("negative-dim", _act([-1]), "shape"),
    ("bool-dim", _act([True]), "shape"),
    ("over-2**31-elements", _act([2**16, 2**16]), "elements"),
    ("over-payload-cap", _act([MAX_ARRAY_BYTES // 4 + 1]), "exceed"),
    ("length-prefix-minus-1", b"\xff\xff\xff\xff{}", "exceeds"),
    ("http-request", b"GET / HTTP/1.1\r\nHost: x\r\n\r\n", "does not speak"),
    ("tls-client-hello", bytes.fromhex("160301020001") + bytes(40), "exceeds"),
    ("not-utf8", _frame(b'{"type": "\xff"}'), "not UTF-8 JSON"),
    ("not-an-object", _frame(b"[1, 2, 3]"), "not an object"),
    ("no-type", _frame(b'{"arrays": []}'), "string 'type'"),
    ("arrays-not-list", _frame(b'{"type": "act", "arrays": {}}'), "not a list"),
    ("object-dtype", _act([1], "|O"), "dtype"),
    ("truncated-header", HELLO[:10], "truncated"),
    ("truncated-payload", _act([4], payload=b"\0" * 15), "truncated message: got 15 of 16"),
    ("truncated-prefix", b"\x00\x00", "truncated"),
]
IDS = [case[0] for case in CORPUS]


def test_killer_frames_are_refused_by_the_parser():
    for name, frame, match in CORPUS:
        t0 = time.perf_counter()
        with pytest.raises(ProtocolError, match=match) as err:
            decode_message(frame)
        assert "\n" not in str(err.value) and len(str(err.value)) < 400, name
        assert time.perf_counter() - t0 < 1.0, name


def test_limits_are_exact():
    deep = "[" * MAX_DEPTH + "]" * MAX_DEPTH
    decode_message(_frame('{"type": "t", "x": ' + deep[1:-1] + "}"))  # the object is one level
    with pytest.raises(ProtocolError, match="deeper"):
        decode_message(_frame('{"type": "t", "x": ' + deep + "}"))
    brackets = '"' + "[{" * 1000 + '\\"]"'  # brackets inside strings do not nest
    assert decode_message(_frame('{"type": "t", "s": ' + brackets + "}"))[0]["s"].startswith("[{")
    decode_message(_frame('{"type": "t", "n": -' + "9" * (MAX_INT_CHARS - 1) + "}"))
    with pytest.raises(ProtocolError, match="integer"):
        decode_message(_frame('{"type": "t", "n": -' + "9" * MAX_INT_CHARS + "}"))
    header, arrays = decode_message(_act([0, 2**31]))  # empty, at the element bound
    assert arrays["obs"].shape == (0, 2**31)
    assert decode_message(_act([1] * MAX_NDIM, payload=b"\0" * 4))[1]["obs"].ndim == MAX_NDIM
    with pytest.raises(ProtocolError, match="exceeds"):
        decode_message((MAX_HEADER_BYTES + 1).to_bytes(4, "big"))


def test_a_huge_declared_array_costs_nothing_until_it_comes():
    frame = _act([MAX_ARRAY_BYTES // 8], "<f8")  # 1 GiB announced, no byte of it sent
    tracemalloc.start()
    try:
        t0 = time.perf_counter()
        with pytest.raises(ProtocolError, match=f"truncated message: got 0 of {MAX_ARRAY_BYTES}"):
            decode_message(frame)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 8 * 2**20 and time.perf_counter() - t0 < 1.0
    big = np.arange(3 * 2**18, dtype=np.float64)  # 6 MiB: read in chunks, still exact
    _, arrays = decode_message(encode_message({"type": "t"}, {"big": big}))
    assert np.array_equal(arrays["big"], big) and arrays["big"].flags.aligned


# ---------------------------------------------------------------- the reference server
class Doubler:
    """A stateful policy (it has reset): doubles the observation."""

    env_kwargs = {"teleport_object": True}

    def reset(self, task_info):
        self.steps = 0

    def act(self, obs):
        self.steps += 1
        return np.asarray(obs, np.float32) * 2


@contextlib.contextmanager
def _running(policy: object, **kwargs) -> Iterator[int]:
    server = PolicyServer(policy, idle_timeout_s=IDLE_S, **kwargs)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield server.port
    finally:
        server.shutdown()
        thread.join(5)
        assert not thread.is_alive()


@pytest.fixture(scope="module")
def port() -> Iterator[int]:
    with _running(Doubler()) as p:
        yield p


ACTION_SPACE = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)


def _served_normally(port: int, acts: int = 3) -> None:
    with RemotePolicy(("127.0.0.1", port), timeout_s=2) as policy:
        assert policy.env_kwargs == {"teleport_object": True}
        policy.reset({"seed": 0, "action_space": ACTION_SPACE})
        for k in range(acts):
            action = policy.act(np.full(3, k, np.float32))
            assert action.dtype == np.float32 and np.array_equal(action, np.full(3, 2 * k))


def _connect(port: int) -> socket.socket:
    return socket.create_connection(("127.0.0.1", port), timeout=5)


def _reply_then_closed(sock: socket.socket) -> dict:
    """The one reply on ``sock``; the server has closed the connection after it (a reset if it left
    bytes unread)."""
    header, _ = recv_message(sock, time.monotonic() + 5)
    with pytest.raises(ConnectionError):
        recv_message(sock, time.monotonic() + 5)
    return header


@pytest.mark.parametrize("frame, match", [case[1:] for case in CORPUS if case[0] != "truncated-prefix"],
                         ids=[i for i in IDS if i != "truncated-prefix"])
def test_killer_frames_get_an_error_and_the_server_survives(port, frame, match):
    with _connect(port) as sock:
        sock.sendall(frame)
        with contextlib.suppress(OSError):  # (the server may have answered and gone already)
            sock.shutdown(socket.SHUT_WR)  # a truncated frame ends here
        header = _reply_then_closed(sock)
    assert header["type"] == "error" and header["message"].startswith("protocol error: ")
    assert match in header["message"] and "\n" not in header["message"]
    _served_normally(port)


@pytest.mark.parametrize("version", [2, 0, True, "1", None, 1.0])
def test_wrong_protocol_version_is_refused(port, version):
    with _connect(port) as sock:
        sock.sendall(encode_message({"type": "hello", "protocol": version}))
        header = _reply_then_closed(sock)
    assert header["type"] == "error" and "use matching versions" in header["message"]
    _served_normally(port)


def test_bad_requests_keep_the_connection(port):
    with _connect(port) as sock:
        sock.sendall(HELLO)
        assert recv_message(sock, time.monotonic() + 5)[0]["type"] == "hello"
        for request in [{"type": "x" * 100_000}, {"type": "act"}, {"type": "reset", "task_info": 3},
                        {"type": "reset", "task_info": {"action_space": {"type": "Box", "dtype": 5}}}]:
            sock.sendall(encode_message(request))
            header, _ = recv_message(sock, time.monotonic() + 5)
            assert header["type"] == "error" and len(header["message"]) < 2100
        sock.sendall(encode_message({"type": "close"}))


def test_a_slow_loris_does_not_hold_up_another_client(port):
    got: list[dict] = []

    def loris():  # one byte of a hello every 0.3 s
        with _connect(port) as sock:
            with contextlib.suppress(OSError):
                for byte in HELLO:
                    sock.sendall(bytes([byte]))
                    time.sleep(0.3)
            with contextlib.suppress(OSError, ProtocolError):
                got.append(recv_message(sock, time.monotonic() + 2)[0])

    thread = threading.Thread(target=loris, daemon=True)
    thread.start()
    time.sleep(0.35)  # the loris is mid-frame
    t0 = time.perf_counter()
    _served_normally(port, acts=10)
    assert time.perf_counter() - t0 < 0.5
    thread.join(IDLE_S + 3)
    assert got and got[0]["type"] == "error" and f"within {IDLE_S:g} s" in got[0]["message"]


def test_an_idle_connection_does_not_block_others(port):
    with _connect(port) as idle:
        t0 = time.perf_counter()
        _served_normally(port)
        assert time.perf_counter() - t0 < 0.5
        header = _reply_then_closed(idle)  # dropped after the idle timeout, with a reason
    assert header["type"] == "error" and "no complete request" in header["message"]
    assert time.perf_counter() - t0 < IDLE_S + 1


def test_connections_are_bounded():
    with _running(Doubler(), max_connections=2) as p, _connect(p) as a, _connect(p) as b:
        with _connect(p) as c:
            header = _reply_then_closed(c)
        assert header["type"] == "error" and "server busy" in header["message"]
        a.close()
        b.close()
        time.sleep(0.1)  # the server sees them go
        _served_normally(p)


def test_a_policy_serves_one_evaluator_at_a_time(port):
    with RemotePolicy(("127.0.0.1", port), timeout_s=2) as first, \
            RemotePolicy(("127.0.0.1", port), timeout_s=2) as second:
        first.reset({"seed": 0})
        second.reset({"seed": 1})  # takes the policy's episode state
        with pytest.raises(PolicyServerError, match="another connection has reset the policy"):
            first.act(np.ones(3, np.float32))
        assert np.array_equal(second.act(np.ones(3, np.float32)), np.full(3, 2.0))
    _served_normally(port)  # both closed: the state is free again


# ---------------------------------------------------------------- hostile servers vs the client
GOOD = {
    "hello": encode_message({"type": "hello", "protocol": 1, "policy": "fake", "env_kwargs": {}}),
    "reset": encode_message({"type": "ok"}),
    "act": encode_message({"type": "action"}, {"action": np.zeros(3, np.float32)}),
}


class Trickle(bytes):
    """A reply sent one byte every 0.3 s."""


class ThenClose(bytes):
    """A reply after which the server closes the connection."""


@contextlib.contextmanager
def _fake_server(**replies: bytes) -> Iterator[int]:
    """A server answering each request of type T with ``replies[T]`` (default: `GOOD`)."""
    listener = socket.create_server(("127.0.0.1", 0))
    listener.settimeout(0.1)
    stop = threading.Event()

    def answer(conn: socket.socket) -> None:
        with conn, contextlib.suppress(OSError, ProtocolError):
            while not stop.is_set():
                kind = recv_message(conn)[0]["type"]
                reply = replies.get(kind, GOOD.get(kind, b""))
                for part in ([reply[i:i + 1] for i in range(len(reply))]
                             if isinstance(reply, Trickle) else [reply]):
                    conn.sendall(part)
                    time.sleep(0.3 if isinstance(reply, Trickle) else 0)
                if isinstance(reply, ThenClose):
                    return

    def accept() -> None:
        with contextlib.suppress(OSError):  # the listener closed: done
            while not stop.is_set():
                with contextlib.suppress(TimeoutError):
                    conn, _ = listener.accept()
                    threading.Thread(target=answer, args=(conn,), daemon=True).start()

    threading.Thread(target=accept, daemon=True).start()
    try:
        yield listener.getsockname()[1]
    finally:
        stop.set()  # the daemon threads end at their next poll or send
        listener.close()


def _fails_fast(call: Callable[[], object], error: type[BaseException], match: str,
                port: int) -> str:
    t0 = time.perf_counter()
    with pytest.raises(error, match=match) as err:
        call()
    message = str(err.value)
    assert time.perf_counter() - t0 < 1.5
    assert "\n" not in message and f"tcp://127.0.0.1:{port}" in message
    return message


def test_a_trickling_server_fails_hello_within_the_timeout():
    with _fake_server(hello=Trickle(GOOD["hello"])) as p:
        policy = RemotePolicy.from_spec(f"tcp://127.0.0.1:{p}?timeout=1")
        _fails_fast(lambda: policy.env_kwargs, TimeoutError, "no complete reply to 'hello' within 1 s", p)


def test_a_trickling_server_fails_act_within_the_timeout():
    with _fake_server(act=Trickle(GOOD["act"])) as p:
        policy = RemotePolicy.from_spec(f"tcp://127.0.0.1:{p}?timeout=1")
        policy.reset({"seed": 0, "action_space": ACTION_SPACE})
        _fails_fast(lambda: policy.act(np.zeros(3)), TimeoutError, "'act' within 1 s", p)


@pytest.mark.parametrize("hello, match", [
    ({"env_kwargs": ["teleport_object"]}, "env_kwargs is a JSON list"),
    ({"env_kwargs": {"no_such_option": 1}}, "not an environment option"),
    ({"env_kwargs": {"teleport_object": "yes"}}, r"env_kwargs\['teleport_object'\] = 'yes'"),
    ({"env_kwargs": {"reward": {"position": [1]}}}, "give a str or null"),
    ({"env_kwargs": {"action_mode": None}}, "give a str"),
    ({"protocol": True}, "protocol True"),
    ({"type": "ok"}, "answered with 'ok'"),
    ({"policy": {"name": "x"}}, "'policy' is a JSON dict"),
])
def test_bogus_hello_replies_are_one_line_errors(hello, match):
    reply = {"type": "hello", "protocol": 1, "policy": "fake", "env_kwargs": {}, **hello}
    with _fake_server(hello=encode_message(reply)) as p:
        policy = RemotePolicy(("127.0.0.1", p), timeout_s=1)
        _fails_fast(lambda: policy.env_kwargs, PolicyServerProtocolError, match, p)


def test_bogus_env_kwargs_stop_evaluate_with_one_line(capsys):
    from dexbench.cli import main

    reply = {"type": "hello", "protocol": 1, "env_kwargs": {"reward": {"nested": [[[]]]}}}
    with _fake_server(hello=encode_message(reply)) as p:
        rc = main(["evaluate", "--task", "DexBench/Relocate-mustard-v2", "--policy",
                   f"tcp://127.0.0.1:{p}?timeout=1", "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "env_kwargs['reward']" in err


@pytest.mark.parametrize("act, match", [
    (encode_message({"type": "action"}, {"action": np.zeros(4, np.float32)}),
     r"shape \(4,\), the action space \(3,\)"),
    (encode_message({"type": "action"}, {"action": np.zeros(3, bool)}), "dtype |b1"),
    (encode_message({"type": "action"}, {"action": np.zeros(3, complex)}), "dtype <c16"),
    (encode_message({"type": "action"}), "not an 'action'"),
    (encode_message({"type": "ok"}), "answered with 'ok'"),
    (encode_message({"type": "error", "message": ["x"]}), "not a string"),
    (_frame('{"type": "action", "x": NaN}'), "NaN"),
    (_frame('{"type": "action", "x": ' + "[" * 50_000 + "]" * 50_000 + "}"), "deeper"),
    (_act([2**63, 0]), "shape"),
    (b"SSH-2.0-OpenSSH_9.6\r\n", "does not speak"),
    (ThenClose(_act([4], payload=b"\0" * 3)), "truncated message: got 3 of 16"),
])
def test_bogus_act_replies_are_one_line_errors(act, match):
    with _fake_server(act=act) as p:
        policy = RemotePolicy(("127.0.0.1", p), timeout_s=1)
        policy.reset({"seed": 0, "action_space": ACTION_SPACE})
        message = _fails_fast(lambda: policy.act(np.zeros(3)), PolicyServerProtocolError, match, p)
        assert "reply to 'act'" in message
        policy.reset({"seed": 1, "action_space": ACTION_SPACE})  # reconnects: a fresh stream


# ---------------------------------------------------------------- fuzz
def _valid_frames() -> list[bytes]:
    fields, arrays = task_info_to_wire({"seed": 3, "action_space": ACTION_SPACE,
                                        "obs_layout": {"a": slice(0, 2)}})
    return [HELLO, encode_message({"type": "act"}, {"obs": np.arange(6, dtype=np.float32)}),
            encode_message({"type": "reset", "task_info": fields}, arrays)]


def _mutate(frame: bytes, edits: list[tuple[int, int, int]]) -> bytes:
    data = bytearray(frame)
    for kind, where, value in edits:
        i = where % (len(data) + 1)
        if kind == 0 and i < len(data):
            data[i] = value  # overwrite
        elif kind == 1:
            data.insert(i, value)
        elif kind == 2:
            del data[i:i + value % 8 + 1]
        else:
            del data[i:]  # truncate
    return bytes(data)


_json = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4),
    max_leaves=20,
)
_arrays_entry = st.fixed_dictionaries({
    "name": st.text(max_size=4), "dtype": st.sampled_from(["<f4", "|u1", "<i8", "|O", 5]),
    "shape": st.lists(st.integers(-2, 2**40), max_size=5) | _json,
})
_header = st.fixed_dictionaries({"type": st.text(max_size=5) | _json},
                                optional={"arrays": st.lists(_arrays_entry, max_size=3) | _json})
_frames = st.one_of(
    st.binary(max_size=300),
    st.builds(_mutate, st.sampled_from(_valid_frames()),
              st.lists(st.tuples(st.integers(0, 3), st.integers(0, 10**6), st.integers(0, 255)),
                       min_size=1, max_size=4)),
    st.builds(lambda h, p: _frame(json.dumps(h, allow_nan=True), p), _header | _json,
              st.binary(max_size=64)),
)


@settings(max_examples=250, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(_frames)
def test_fuzzed_frames_raise_only_protocol_errors(data):
    try:
        header, arrays = decode_message(data)
    except ProtocolError as exc:
        assert "\n" not in str(exc)
        return
    assert isinstance(header, dict) and isinstance(header["type"], str)
    assert all(isinstance(a, np.ndarray) for a in arrays.values())
