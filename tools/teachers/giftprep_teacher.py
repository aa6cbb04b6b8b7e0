"""The teacher side of the giftprep-teacher/1 protocol (schemas/teacher_protocol/README.md).

Standard library and numpy only. A teacher is a function from one frame (all views of one time
step, primary view first) to patch features; `serve` does the rest:

    import giftprep_teacher as gt

    def infer(frame):                      # frame: gt.Frame
        feats = ...                        # [V, Hg, Wg, D] float32 or float16
        return {"features": feats}         # optionally "valid": uint8 [V, Hg, Wg]

    gt.serve({"teacher_id": "mine/v1", "grid": [Hg, Wg], "dim": D, "inputs": ["rgb"]}, infer)

`infer` may raise TeacherError (or any Exception): the stage gets an `error` reply for that
frame, which fails that episode only, and the process stays in use. Logs go to stderr (`log`);
stdout carries protocol messages only, so `serve` points sys.stdout at stderr (a stray print()
cannot corrupt the stream).
"""

import json
import sys
import traceback

import numpy as np

PROTOCOL = "giftprep-teacher/1"

# Protocol dtype -> numpy dtype (little-endian, whatever the host).
DTYPES = {
    "U8": np.dtype("u1"),
    "U16": np.dtype("<u2"),
    "F16": np.dtype("<f2"),
    "F32": np.dtype("<f4"),
}


class ProtocolError(Exception):
    """The stage sent something the protocol does not allow (or the stream broke mid-message)."""


class TeacherError(Exception):
    """Raised by an infer function to fail one frame with a message (an `error` reply)."""


def log(*parts):
    print(*parts, file=sys.stderr, flush=True)


def _read_exact(stream, n):
    chunks = []
    left = n
    while left > 0:
        chunk = stream.read(left)
        if not chunk:
            raise ProtocolError(f"end of input after {n - left} of {n} payload bytes")
        chunks.append(chunk)
        left -= len(chunk)
    return b"".join(chunks)


def read_message(stream):
    """Reads one message: (header dict, {name: numpy array}), or None at a clean end of input.

    Arrays are read-only views of the payload, in the header's dtype and shape.
    """
    line = stream.readline()
    if not line:
        return None
    if not line.endswith(b"\n"):
        raise ProtocolError("end of input in the middle of a header line")
    try:
        header = json.loads(line)
    except ValueError as e:
        raise ProtocolError(f"header is not JSON: {e}: {line[:200]!r}") from None
    if not isinstance(header, dict):
        raise ProtocolError(f"header is not a JSON object: {line[:200]!r}")
    specs = header.get("tensors", [])
    if not isinstance(specs, list):
        raise ProtocolError("'tensors' is not a list")
    tensors = {}
    for spec in specs:
        if not isinstance(spec, dict):
            raise ProtocolError(f"a 'tensors' entry is not an object: {spec!r}")
        name, dtype, shape, size = (spec.get(k) for k in ("name", "dtype", "shape", "bytes"))
        if dtype not in DTYPES:
            raise ProtocolError(f"tensor {name!r} has unknown dtype {dtype!r}")
        if not isinstance(shape, list) or not all(isinstance(d, int) and d >= 0 for d in shape):
            raise ProtocolError(f"tensor {name!r} has shape {shape!r}")
        shape = tuple(shape)
        expected = int(np.prod(shape, dtype=np.int64)) * DTYPES[dtype].itemsize
        if size != expected:
            raise ProtocolError(f"tensor {name!r}: bytes {size} but shape {list(shape)} {dtype} "
                                f"is {expected}")
        data = _read_exact(stream, size)
        tensors[name] = np.frombuffer(data, dtype=DTYPES[dtype]).reshape(shape)
    return header, tensors


def _dtype_name(array):
    for name, dtype in DTYPES.items():
        if array.dtype.kind == dtype.kind and array.dtype.itemsize == dtype.itemsize:
            return name
    raise ValueError(f"no protocol dtype for numpy dtype {array.dtype}")


def encode_message(header, tensors=()):
    """Returns the bytes of one message. `tensors` is a list of (name, numpy array) pairs, or a
    dict (insertion order); each array is sent row-major, little-endian."""
    items = list(tensors.items()) if isinstance(tensors, dict) else list(tensors)
    header = dict(header)
    payload = []
    if items:
        header["tensors"] = []
        for name, array in items:
            array = np.asarray(array)
            dtype = _dtype_name(array)
            data = np.ascontiguousarray(array, dtype=DTYPES[dtype]).tobytes()
            header["tensors"].append({"name": name, "dtype": dtype, "shape": list(array.shape),
                                      "bytes": len(data)})
            payload.append(data)
    return (json.dumps(header, separators=(",", ":")) + "\n").encode() + b"".join(payload)


def write_message(stream, header, tensors=()):
    stream.write(encode_message(header, tensors))
    stream.flush()


class View:
    """One view of a frame: name, height, width, K (3x3 list), rgb uint8 [H, W, 3] and, when the
    teacher asked for depth, depth float32 [H, W] (z-depth in metres)."""

    def __init__(self, name, height, width, K, rgb, depth=None):
        self.name, self.height, self.width, self.K = name, height, width, K
        self.rgb, self.depth = rgb, depth


class Frame:
    """All views of one time step, primary view first (the order to give them to the model)."""

    def __init__(self, episode, header, views):
        self.episode = episode  # the `episode` message (dict)
        self.episode_id = header["episode_id"]
        self.frame = header["frame"]
        self.source_frame = header.get("source_frame", self.frame)
        self.views = views


def _frame_views(episode, header, tensors, wants_depth):
    """Checks a frame message against its episode message and returns its View list."""
    if episode is None:
        raise TeacherError("a frame arrived before any episode message")
    if header.get("episode_id") != episode["episode_id"]:
        raise TeacherError(f"frame of episode {header.get('episode_id')!r} inside episode "
                           f"{episode['episode_id']!r}")
    expected_names = []
    views = []
    for v in episode["views"]:
        name, h, w = v["name"], v["height"], v["width"]
        rgb = tensors.get(f"{name}/rgb")
        if rgb is None or rgb.dtype != np.uint8 or rgb.shape != (h, w, 3):
            got = None if rgb is None else f"{rgb.dtype} {list(rgb.shape)}"
            raise TeacherError(f"view {name!r}: expected '{name}/rgb' U8 [{h}, {w}, 3], got {got}")
        expected_names.append(f"{name}/rgb")
        depth = None
        if wants_depth:
            depth = tensors.get(f"{name}/depth")
            if depth is None or depth.dtype != np.float32 or depth.shape != (h, w):
                got = None if depth is None else f"{depth.dtype} {list(depth.shape)}"
                raise TeacherError(f"view {name!r}: expected '{name}/depth' F32 [{h}, {w}], "
                                   f"got {got}")
            expected_names.append(f"{name}/depth")
        views.append(View(name, h, w, v.get("K"), rgb, depth))
    if list(tensors) != expected_names:
        raise TeacherError(f"frame tensors {list(tensors)}, expected {expected_names}")
    return views


class Reply:
    """What an infer function may return instead of a dict of tensors, to send a reply header of
    its own making (fields override "type": "features" and "frame")."""

    def __init__(self, header, tensors=()):
        self.header, self.tensors = header, tensors


def serve(hello, infer, on_episode=None, stdin=None, stdout=None):
    """Runs the teacher: sends `hello` (protocol and type are filled in), then answers every
    frame with `infer(frame)`. `on_episode(episode_dict)` is called for each episode message.
    Returns 0 at the end of input (the stage closed our stdin); exits 2 on a protocol error."""
    stdin = stdin if stdin is not None else sys.stdin.buffer
    if stdout is None:
        stdout = sys.stdout.buffer
        sys.stdout = sys.stderr  # stray prints must not corrupt the protocol stream
    hello = dict(hello, type="hello", protocol=PROTOCOL)
    hello.setdefault("inputs", ["rgb"])
    wants_depth = "depth" in hello["inputs"]
    write_message(stdout, hello)

    episode = None
    while True:
        try:
            message = read_message(stdin)
        except ProtocolError as e:
            log(f"giftprep_teacher: protocol error: {e}")
            sys.exit(2)
        if message is None:
            return 0
        header, tensors = message
        kind = header.get("type")
        if kind == "episode":
            episode = header
            if on_episode is not None:
                on_episode(header)
            continue
        if kind != "frame":
            log(f"giftprep_teacher: ignoring a message of type {kind!r}")
            continue
        frame_number = header.get("frame")
        reply_header = {"type": "features", "frame": frame_number}
        try:
            frame = Frame(episode, header, _frame_views(episode, header, tensors, wants_depth))
            result = infer(frame)
            if isinstance(result, Reply):
                reply = encode_message(dict(reply_header, **result.header), result.tensors)
            else:
                reply = encode_message(reply_header, result)
        except TeacherError as e:
            reply = encode_message({"type": "error", "frame": frame_number, "message": str(e)})
        except Exception as e:  # the model failed on this frame (CUDA OOM, ...): report it
            traceback.print_exc(file=sys.stderr)
            reply = encode_message({"type": "error", "frame": frame_number,
                                    "message": f"{type(e).__name__}: {e}"})
        stdout.write(reply)
        stdout.flush()
