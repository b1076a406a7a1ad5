"""The model process of a standalone softroll FMU (``softroll build --standalone``).

The FMU's binary (``softroll_proxy.c``) starts this script in the interpreter the FMU carries
(``resources/runtime``), one process per instance, and forwards each FMI call over a Unix socket. Here each
call goes to the FMU's ordinary binary, softroll's native loader (``resources/runtime/<Model>.so``), through
ctypes: the model runs exactly as in an ordinary FMU, only in its own process, whatever the host's Python.

Wire format (native byte order, both ends on one machine): a request is ``u32 op, u32 length, payload``; a
reply ``u32 length`` then ``i32 status, u32 n_logs, n_logs x (i32 status, str category, str message)`` and the
call's results. ``str`` is ``u32 length`` and UTF-8 bytes. The ops are :data:`OPS`, in the order of
``softroll_proxy.c``'s ``enum op``.

``--probe FOLDER OUT`` runs a scripted session on the ordinary FMU extracted in FOLDER (instantiate, set up,
initialise, step, read every variable, save, restore and serialise the state, a refused call, free) and
writes the files of every module it imported to OUT (JSON): what the build bundles into the runtime.
Standard library only.
"""
from __future__ import annotations

import ctypes
import os
import socket
import struct
import sys

OPS = ("instantiate", "free", "set_debug_logging", "setup_experiment", "enter_initialization_mode",
       "exit_initialization_mode", "terminate", "reset", "get_real", "get_integer", "get_boolean", "get_string",
       "set_real", "set_integer", "set_boolean", "set_string", "do_step", "cancel_step", "get_status",
       "get_real_status", "get_integer_status", "get_boolean_status", "get_string_status", "get_fmu_state",
       "set_fmu_state", "free_fmu_state", "serialized_fmu_state_size", "serialize_fmu_state",
       "deserialize_fmu_state", "get_directional_derivative", "set_real_input_derivatives",
       "get_real_output_derivatives")
ERROR = 3

c_int, c_uint, c_double, c_size_t, c_void_p, c_char_p = (ctypes.c_int, ctypes.c_uint, ctypes.c_double,
                                                         ctypes.c_size_t, ctypes.c_void_p, ctypes.c_char_p)
LOGGER = ctypes.CFUNCTYPE(None, c_void_p, c_char_p, c_int, c_char_p, c_char_p)   # called without varargs
_libc = ctypes.CDLL(None)


class Callbacks(ctypes.Structure):
    _fields_ = [("logger", LOGGER), ("allocateMemory", c_void_p), ("freeMemory", c_void_p),
                ("stepFinished", c_void_p), ("componentEnvironment", c_void_p)]


class Reader:
    """The fields of one request's payload, in order."""

    def __init__(self, data: bytes):
        self.data, self.at = data, 0

    def take(self, fmt: str):
        values = struct.unpack_from("=" + fmt, self.data, self.at)
        self.at += struct.calcsize("=" + fmt)
        return values if len(values) > 1 else values[0]

    def array(self, code: str, n: int) -> list:
        values = struct.unpack_from(f"={n}{code}", self.data, self.at)
        self.at += struct.calcsize(f"={n}{code}")
        return list(values)

    def bytes_(self) -> bytes:
        n = self.take("I")
        self.at += n
        return self.data[self.at - n:self.at]

    def text(self) -> bytes:
        return self.bytes_()


def pack_text(text: bytes) -> bytes:
    return struct.pack("=I", len(text)) + text


class Model:
    """The ordinary binary (``library``) and the one instance of it this process serves."""

    def __init__(self, library: str):
        self.lib = ctypes.CDLL(library)
        self.logs: list[bytes] = []
        self.logger = LOGGER(self._log)
        self.callbacks = Callbacks(self.logger, ctypes.cast(_libc.calloc, c_void_p),
                                   ctypes.cast(_libc.free, c_void_p), None, None)
        self.component = None
        self.strings: list = []
        self._types()

    def _types(self) -> None:
        lib = self.lib
        lib.fmi2Instantiate.restype = c_void_p
        lib.fmi2Instantiate.argtypes = [c_char_p, c_int, c_char_p, c_char_p, ctypes.POINTER(Callbacks), c_int, c_int]
        lib.fmi2FreeInstance.argtypes = [c_void_p]
        lib.fmi2FreeInstance.restype = None
        for name in ("fmi2EnterInitializationMode", "fmi2ExitInitializationMode", "fmi2Terminate", "fmi2Reset",
                     "fmi2CancelStep"):
            getattr(lib, name).argtypes = [c_void_p]

    def _log(self, env, instance, status, category, message) -> None:
        text = (message or b"").replace(b"%%", b"%")             # the loader escapes '%' for printf
        self.logs.append(struct.pack("=i", status) + pack_text(category or b"") + pack_text(text))

    def reply(self, status: int, data: bytes = b"") -> bytes:
        logs, self.logs = self.logs, []
        body = struct.pack("=iI", status, len(logs)) + b"".join(logs) + data
        return struct.pack("=I", len(body)) + body

    # ------------------------------------------------------------------ the calls
    def call(self, op: str, r: Reader) -> bytes:
        lib, c = self.lib, self.component
        if op == "instantiate":
            fmu_type, visible, logging_on = r.take("iii")
            name, guid, resources = r.text(), r.text(), r.text()
            self.component = lib.fmi2Instantiate(name, fmu_type, guid, resources, ctypes.byref(self.callbacks),
                                                 visible, logging_on)
            return self.reply(0 if self.component else ERROR)
        if op == "free":
            if c:
                lib.fmi2FreeInstance(c)
            self.component = None
            return self.reply(0)
        if op == "set_debug_logging":
            on, n = r.take("iI")
            categories = (c_char_p * max(n, 1))(*[r.text() for _ in range(n)])
            return self.reply(lib.fmi2SetDebugLogging(c_void_p(c), on, c_size_t(n), categories))
        if op == "setup_experiment":
            tol_defined, tol, start, stop_defined, stop = r.take("iddid")
            return self.reply(lib.fmi2SetupExperiment(c_void_p(c), tol_defined, c_double(tol), c_double(start),
                                                      stop_defined, c_double(stop)))
        if op in ("enter_initialization_mode", "exit_initialization_mode", "terminate", "reset", "cancel_step"):
            name = "fmi2" + "".join(w.capitalize() for w in op.split("_"))
            return self.reply(getattr(lib, name)(c))
        if op in ("get_real", "get_integer", "get_boolean", "get_string"):
            n = r.take("I")
            vr = (c_uint * max(n, 1))(*r.array("I", n))
            kind = op[4:]
            if kind == "string":
                values = (c_char_p * max(n, 1))()
                status = lib.fmi2GetString(c_void_p(c), vr, c_size_t(n), values)
                return self.reply(status, b"".join(pack_text(values[i] or b"") for i in range(n)))
            ctype, code = (c_double, "d") if kind == "real" else (c_int, "i")
            values = (ctype * max(n, 1))()
            status = getattr(lib, f"fmi2Get{kind.capitalize()}")(c_void_p(c), vr, c_size_t(n), values)
            return self.reply(status, struct.pack(f"={n}{code}", *values[:n]))
        if op in ("set_real", "set_integer", "set_boolean", "set_string"):
            n = r.take("I")
            vr = (c_uint * max(n, 1))(*r.array("I", n))
            kind = op[4:]
            if kind == "string":
                values = (c_char_p * max(n, 1))(*[r.text() for _ in range(n)])
            elif kind == "real":
                values = (c_double * max(n, 1))(*r.array("d", n))
            else:
                values = (c_int * max(n, 1))(*r.array("i", n))
            return self.reply(getattr(lib, f"fmi2Set{kind.capitalize()}")(c_void_p(c), vr, c_size_t(n), values))
        if op == "do_step":
            t, h, no_prior = r.take("ddi")
            return self.reply(lib.fmi2DoStep(c_void_p(c), c_double(t), c_double(h), no_prior))
        if op in ("get_status", "get_real_status", "get_integer_status", "get_boolean_status", "get_string_status"):
            kind = r.take("i")
            if op == "get_string_status":
                value = c_char_p()
                status = lib.fmi2GetStringStatus(c_void_p(c), kind, ctypes.byref(value))
                return self.reply(status, pack_text(value.value or b""))
            ctype, code = {"get_real_status": (c_double, "d")}.get(op, (c_int, "i"))
            value = ctype()
            name = {"get_status": "fmi2GetStatus", "get_real_status": "fmi2GetRealStatus",
                    "get_integer_status": "fmi2GetIntegerStatus", "get_boolean_status": "fmi2GetBooleanStatus"}[op]
            status = getattr(lib, name)(c_void_p(c), kind, ctypes.byref(value))
            return self.reply(status, struct.pack("=" + code, value.value))
        if op == "get_fmu_state":
            state = c_void_p(r.take("Q") or None)
            status = lib.fmi2GetFMUstate(c_void_p(c), ctypes.byref(state))
            return self.reply(status, struct.pack("=Q", state.value or 0))
        if op in ("set_fmu_state", "free_fmu_state", "serialized_fmu_state_size"):
            state = c_void_p(r.take("Q") or None)
            if op == "set_fmu_state":
                return self.reply(lib.fmi2SetFMUstate(c_void_p(c), state))
            if op == "free_fmu_state":
                status = lib.fmi2FreeFMUstate(c_void_p(c), ctypes.byref(state))
                return self.reply(status)
            size = c_size_t()
            status = lib.fmi2SerializedFMUstateSize(c_void_p(c), state, ctypes.byref(size))
            return self.reply(status, struct.pack("=Q", size.value))
        if op == "serialize_fmu_state":
            state, size = r.take("QQ")
            buffer = ctypes.create_string_buffer(max(size, 1))
            status = lib.fmi2SerializeFMUstate(c_void_p(c), c_void_p(state or None), buffer, c_size_t(size))
            return self.reply(status, buffer.raw[:size])
        if op == "deserialize_fmu_state":
            data = r.bytes_()
            state = c_void_p()
            status = lib.fmi2DeSerializeFMUstate(c_void_p(c), data, c_size_t(len(data)), ctypes.byref(state))
            return self.reply(status, struct.pack("=Q", state.value or 0))
        if op == "get_directional_derivative":
            n_unknown, n_known = r.take("II")
            unknown = (c_uint * max(n_unknown, 1))(*r.array("I", n_unknown))
            known = (c_uint * max(n_known, 1))(*r.array("I", n_known))
            dv_known = (c_double * max(n_known, 1))(*r.array("d", n_known))
            dv_unknown = (c_double * max(n_unknown, 1))()
            status = lib.fmi2GetDirectionalDerivative(c_void_p(c), unknown, c_size_t(n_unknown), known,
                                                      c_size_t(n_known), dv_known, dv_unknown)
            return self.reply(status, struct.pack(f"={n_unknown}d", *dv_unknown[:n_unknown]))
        if op in ("set_real_input_derivatives", "get_real_output_derivatives"):
            n = r.take("I")
            vr = (c_uint * max(n, 1))(*r.array("I", n))
            order = (c_int * max(n, 1))(*r.array("i", n))
            values = (c_double * max(n, 1))(*(r.array("d", n) if op.startswith("set") else []))
            name = "fmi2SetRealInputDerivatives" if op.startswith("set") else "fmi2GetRealOutputDerivatives"
            status = getattr(lib, name)(c_void_p(c), vr, c_size_t(n), order, values)
            return self.reply(status, b"" if op.startswith("set") else struct.pack(f"={n}d", *values[:n]))
        return self.reply(ERROR)


def _receive(sock: socket.socket, n: int) -> bytes:
    chunks, left = [], n
    while left:
        chunk = sock.recv(left)
        if not chunk:
            raise EOFError
        chunks.append(chunk)
        left -= len(chunk)
    return b"".join(chunks)


#: non-blocking tries for the next request before a blocking wait: a host calls again within microseconds
#: mostly, and a request caught so does not wait for this process to be woken
SPINS = 300


def _next(sock: socket.socket) -> bytes:
    """The next bytes from ``sock``: polled for a while, then waited for."""
    for _ in range(SPINS):
        try:
            return sock.recv(1 << 16, socket.MSG_DONTWAIT)
        except BlockingIOError:
            pass
    return sock.recv(1 << 16)


def serve(fd: int, library: str) -> None:
    """Answer the proxy's calls on the socket ``fd`` until it sends ``free`` or closes it."""
    sock = socket.socket(fileno=fd)
    model = Model(library)
    pending = b""
    while True:
        try:
            while len(pending) < 8:             # a request usually arrives whole, in one recv
                chunk = _next(sock)
                if not chunk:
                    raise EOFError
                pending += chunk
            op, length = struct.unpack_from("=II", pending)
            if len(pending) < 8 + length:
                pending += _receive(sock, 8 + length - len(pending))
            payload, pending = pending[8:8 + length], pending[8 + length:]
        except EOFError:                        # the host went away: free the instance, as it would have
            if model.component:
                model.lib.fmi2FreeInstance(model.component)
            return
        name = OPS[op] if op < len(OPS) else "unknown"
        try:
            reply = model.call(name, Reader(payload))
        except Exception as exc:                # a malformed request: an error of this call, the process lives on
            model.logs.append(struct.pack("=i", ERROR) + pack_text(b"logStatusError")
                              + pack_text(f"{name}: the model process could not serve the call: {exc!r}".encode()))
            reply = model.reply(ERROR)
        sock.sendall(reply)
        if name == "free":
            return


def probe(folder: str, out: str) -> None:
    """A scripted session on the ordinary FMU extracted in ``folder``; the imported modules' files to ``out``."""
    import json
    from xml.etree import ElementTree

    root = ElementTree.parse(os.path.join(folder, "modelDescription.xml")).getroot()
    identifier = root.find("CoSimulation").get("modelIdentifier")
    model = Model(os.path.join(folder, "binaries", "linux64", identifier + ".so"))
    by_type: dict[str, list[int]] = {"Real": [], "Integer": [], "Boolean": [], "String": []}
    for v in root.iter("ScalarVariable"):
        kind = next(child.tag for child in v)
        by_type[kind].append(int(v.get("valueReference")))

    def run(op: str, payload: bytes = b"") -> int:
        return struct.unpack_from("=i", model.call(op, Reader(payload)), 4)[0]

    def refs(kind: str) -> bytes:
        return struct.pack(f"=I{len(by_type[kind])}I", len(by_type[kind]), *by_type[kind])

    uri = ("file://" + os.path.abspath(os.path.join(folder, "resources"))).encode()
    run("instantiate", struct.pack("=iii", 1, 0, 1) + pack_text(b"probe") + pack_text(b"") + pack_text(uri))
    run("setup_experiment", struct.pack("=iddid", 0, 0.0, 0.0, 0, 0.0))
    run("enter_initialization_mode")
    run("exit_initialization_mode")
    for k in range(5):
        run("do_step", struct.pack("=ddi", k * 1e-3, 1e-3, 1))
    for kind in ("real", "integer", "boolean", "string"):
        run("get_" + kind, refs(kind.capitalize()))
    reply = model.call("get_fmu_state", Reader(struct.pack("=Q", 0)))
    state = struct.unpack_from("=Q", reply, len(reply) - 8)[0]
    run("set_fmu_state", struct.pack("=Q", state))
    reply = model.call("serialized_fmu_state_size", Reader(struct.pack("=Q", state)))
    size = struct.unpack_from("=Q", reply, len(reply) - 8)[0]
    data = model.call("serialize_fmu_state", Reader(struct.pack("=QQ", state, size)))[-size:]
    run("deserialize_fmu_state", pack_text(data))
    run("free_fmu_state", struct.pack("=Q", state))
    run("do_step", struct.pack("=ddi", 5e-3, -1.0, 1))                 # refused: the error path's modules
    run("terminate")
    run("free")
    files = sorted({os.path.realpath(m.__file__) for m in list(sys.modules.values())
                    if getattr(m, "__file__", None)})
    with open(out, "w", encoding="utf-8") as f:
        json.dump({"files": files, "logs": len(model.logs)}, f)


if __name__ == "__main__":
    if sys.argv[1:2] == ["--probe"]:
        probe(sys.argv[2], sys.argv[3])
    else:
        serve(int(sys.argv[1]), sys.argv[2])
