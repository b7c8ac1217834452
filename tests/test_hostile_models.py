"""Model files as hostile input: what a crafted SB3 zip, ``policy.pth``, ``vecnormalize.pkl`` or
``.msgpack`` expert can make the loaders do (issue 34, items 3, 4, 9 and 10).

Every outcome must be a one-line :class:`GailjaxError` naming the file, or a correct load; never
a crash, a hang, a memory blow-up or a traceback. The pickles here are assembled op by op
(``_ops``), so each attack is exactly the bytes a hostile colleague would write. Nothing here
compiles a JAX program: the loaders are tested below the network.
"""

import collections
import io
import json
import os
import pickle
import pickletools
import shutil
import subprocess
import sys
import time
import tracemalloc
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from gailjax.errors import GailjaxError
from gailjax.experts import safe_pickle, zoo
from gailjax.experts.safe_pickle import Inert, read_torch_state, read_vecnormalize
from gailjax.experts.sb3 import read_sb3

DATA = Path(__file__).parent / "data" / "sb3"
SAFE_PICKLE = Path(safe_pickle.__file__)
VECNORMALIZE = DATA / "ppo_mountaincar_vecnormalize.vecnormalize.pkl"
MOUNTAINCAR = DATA / "ppo_mountaincar_vecnormalize.zip"

# --- a pickle assembler -------------------------------------------------------------------------

PROTO, STOP, MARK, TUPLE, REDUCE, BUILD = b"\x80\x03", b".", b"(", b"t", b"R", b"b"
EMPTY_DICT, EMPTY_LIST, EMPTY_TUPLE, SETITEMS, APPEND = b"}", b"]", b")", b"u", b"a"
NEWOBJ, BINPERSID, POP = b"\x81", b"Q", b"0"


def _atom(value) -> bytes:
    """The ops that push ``value`` (str, int, tuple of those, ...), with no memo."""
    buffer = io.BytesIO()
    pickler = pickle.Pickler(buffer, protocol=3)  # bytes as BINBYTES; no frames
    pickler.fast = True  # no memo ops: fragments can be joined freely
    pickler.dump(value)
    return buffer.getvalue()[2:-1]


def _global(module: str, name: str) -> bytes:
    return b"c" + f"{module}\n{name}\n".encode()


def _put(index: int) -> bytes:
    return b"r" + index.to_bytes(4, "little")


def _get(index: int) -> bytes:
    return b"j" + index.to_bytes(4, "little")


def _ops(*parts: bytes) -> bytes:
    return PROTO + b"".join(parts) + STOP


def _dict(items: dict[str, bytes]) -> bytes:
    """A dict whose values are op fragments."""
    body = b"".join(_atom(k) + v for k, v in items.items())
    return EMPTY_DICT + MARK + body + SETITEMS


def _shared_lists(depth: int, first_memo: int = 0) -> bytes:
    """[[x, x], [x, x]] ... ``depth`` levels, each level holding the one below twice (memo)."""
    out = EMPTY_LIST + _put(first_memo) + POP
    for level in range(1, depth + 1):
        below = _get(first_memo + level - 1)
        out += MARK + below + below + b"l" + _put(first_memo + level) + POP
    return out + _get(first_memo + depth)


# --- PyTorch state dicts ------------------------------------------------------------------------


def _tensor(key: str, size, stride, offset=0, storage="FloatStorage", numel=None) -> bytes:
    """``torch._utils._rebuild_tensor_v2(storage key, offset, size, stride, False, {})``."""
    numel = int(np.prod(size)) if numel is None else numel
    pid = MARK + _atom("storage") + _global("torch", storage) + _atom(key) + _atom("cpu")
    pid += _atom(numel) + TUPLE + BINPERSID
    args = pid + _atom(offset) + _atom(tuple(size)) + _atom(tuple(stride)) + _atom(False)
    args += _global("collections", "OrderedDict") + EMPTY_TUPLE + REDUCE
    return _global("torch._utils", "_rebuild_tensor_v2") + MARK + args + TUPLE + REDUCE


def _state_dict(items: dict[str, bytes]) -> bytes:
    return _global("collections", "OrderedDict") + EMPTY_TUPLE + REDUCE + _dict(items)[1:]


def _torch_zip(pickle_bytes: bytes, storages: dict[str, bytes], deflate=False) -> bytes:
    """What ``torch.save`` writes: archive/data.pkl, archive/data/<key>, archive/byteorder."""
    buffer = io.BytesIO()
    method = zipfile.ZIP_DEFLATED if deflate else zipfile.ZIP_STORED
    with zipfile.ZipFile(buffer, "w", method, compresslevel=1) as z:
        z.writestr("archive/data.pkl", pickle_bytes)
        z.writestr("archive/byteorder", "little")
        for key, raw in storages.items():
            z.writestr(f"archive/data/{key}", raw)
        z.writestr("archive/version", "3\n")
    return buffer.getvalue()


WEIGHT = np.arange(6, dtype=np.float32).reshape(2, 3)


def _one_tensor_pth(extra: dict[str, bytes] | None = None, **storages: bytes) -> bytes:
    """A valid state dict {'w': WEIGHT} (plus ``extra`` entries) and ``storages``."""
    items = {"w": _tensor("0", (2, 3), (3, 1))} | (extra or {})
    return _torch_zip(_ops(_state_dict(items)), {"0": WEIGHT.tobytes(), **storages})


def _sb3_zip(tmp_path: Path, pth: bytes | None = None, data: bytes | None = None) -> Path:
    """dqn_cartpole.zip with its policy.pth and/or data replaced."""
    out = tmp_path / "model.zip"
    with (
        zipfile.ZipFile(DATA / "dqn_cartpole.zip") as zin,
        zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zout,
    ):
        for name in zin.namelist():
            content = zin.read(name)
            if name == "policy.pth" and pth is not None:
                content = pth
            if name == "data" and data is not None:
                content = data
            zout.writestr(name, content)
    return out


class _Peak:
    """The peak of Python and numpy allocations (tracemalloc) inside the block, in bytes."""

    def __enter__(self):
        tracemalloc.start()
        self.start = time.perf_counter()
        return self

    def __exit__(self, *exc):
        self.peak = tracemalloc.get_traced_memory()[1]
        self.seconds = time.perf_counter() - self.start
        tracemalloc.stop()


def _refused(data: bytes, match: str, source: str = "policy.pth"):
    """read_torch_state(data) raises one GailjaxError line starting with ``source``."""
    with pytest.raises(GailjaxError, match=match) as info:
        read_torch_state(data, source)
    message = str(info.value)
    assert message.startswith(f"{source}: ") and "\n" not in message
    return message


def test_real_state_dicts_load_bit_identically():
    """Every fixture's tensors are exactly the bytes of their storages (a reference decoder
    reading the same pickle with a permissive, test-only unpickler)."""
    for zip_path in sorted(DATA.glob("*.zip")):
        with zipfile.ZipFile(zip_path) as z:
            pth = z.read("policy.pth")
        state = read_torch_state(pth, zip_path.name)
        if not zipfile.is_zipfile(io.BytesIO(pth)):
            continue  # the legacy layout: test_legacy_pytorch_format_reads_the_same_weights
        with zipfile.ZipFile(io.BytesIO(pth)) as inner:
            (pkl,) = [n for n in inner.namelist() if n.endswith("/data.pkl")]
            prefix = pkl[: -len("data.pkl")]
            reference = _reference_tensors(
                inner.read(pkl), lambda k, prefix=prefix: inner.read(f"{prefix}data/{k}")
            )
        assert list(state) == list(reference), zip_path.name
        for name, array in state.items():
            assert array.dtype == reference[name].dtype and array.shape == reference[name].shape
            assert array.tobytes() == reference[name].tobytes(), (zip_path.name, name)


def _reference_tensors(pkl: bytes, storage) -> dict:
    dtypes = {"FloatStorage": "<f4", "LongStorage": "<i8", "DoubleStorage": "<f8"}

    class Reference(pickle.Unpickler):
        def find_class(self, module, name):
            if name == "OrderedDict":
                return collections.OrderedDict
            if module == "torch":
                return dtypes[name]
            return lambda st, offset, size, stride, *_: (st, offset, size, stride)

        def persistent_load(self, pid):
            return pid

    out = {}
    for name, (pid, offset, size, stride) in Reference(io.BytesIO(pkl)).load().items():
        flat = np.frombuffer(storage(pid[2]), pid[1])
        count = int(np.prod(size))
        assert stride == tuple(int(np.prod(size[i + 1 :])) for i in range(len(size)))
        out[name] = flat[offset : offset + count].reshape(size).astype(pid[1][1:])
    return out


# --- item 4: resource attacks, bounded before anything is read -----------------------------------


def test_shared_references_80_deep_are_refused_at_once():
    """14 KB of lists sharing references 80 levels deep: 2^80 paths for a walk that follows
    each reference; refused by depth, in well under a second."""
    data = _one_tensor_pth({"x": _shared_lists(80)})
    start = time.perf_counter()
    _refused(data, "nested more than .* levels deep")
    assert time.perf_counter() - start < 2


def test_shared_references_under_the_depth_cap_are_walked_once_each():
    """28 levels (2^28 paths) is within the depth cap: each list is visited once."""
    data = _one_tensor_pth({"x": _shared_lists(28)})
    start = time.perf_counter()
    state = read_torch_state(data, "policy.pth")
    assert time.perf_counter() - start < 2
    np.testing.assert_array_equal(state["w"], WEIGHT)


def test_a_dict_key_of_shared_tuples_is_refused_before_it_is_hashed():
    """A dict key nested 80 levels of (t, t): hashing it takes 2^80 steps inside pickle itself,
    where no later check can help: the pre-scan refuses any key but a str, bytes or number."""
    key = EMPTY_TUPLE + _put(0) + POP
    for level in range(1, 81):
        key += _get(level - 1) + _get(level - 1) + b"\x86" + _put(level) + POP
    key += _get(80)
    pkl = _ops(_global("collections", "OrderedDict"), EMPTY_TUPLE, REDUCE, key, _atom(1), b"s")
    start = time.perf_counter()
    _refused(_torch_zip(pkl, {}), "a dict key that is not a str, bytes or number")
    assert time.perf_counter() - start < 2


def test_a_list_containing_itself_is_one_line():
    data = _one_tensor_pth({"x": EMPTY_LIST + _put(0) + _get(0) + APPEND})
    _refused(data, "contains itself")


def test_an_unused_storage_is_never_read():
    """A 64 MiB storage (64 KiB deflated) that no tensor uses: skipped, not decompressed
    (the issue's 3 GiB one took 44 s and 6.3 GB)."""
    pkl = _ops(_state_dict({"w": _tensor("0", (2, 3), (3, 1))}))
    data = _torch_zip(pkl, {"0": WEIGHT.tobytes(), "1": bytes(64 << 20)}, deflate=True)
    assert len(data) < 1 << 20
    with _Peak() as cost:
        state = read_torch_state(data, "policy.pth")
    np.testing.assert_array_equal(state["w"], WEIGHT)
    assert cost.peak < 8 << 20, cost.peak


def test_a_storage_far_larger_than_its_tensors_is_refused_before_reading():
    """One float viewing an 8 MiB storage: what is read is bounded by what the tensors need."""
    pkl = _ops(_state_dict({"w": _tensor("0", (1,), (1,), numel=2 << 20)}))
    data = _torch_zip(pkl, {"0": bytes(8 << 20)}, deflate=True)
    with _Peak() as cost:
        _refused(data, "storage '0' holds 8388608 bytes but its tensors need 4")
    assert cost.peak < 4 << 20, cost.peak


def test_the_model_size_limit(monkeypatch):
    """Tensors of more bytes than MAX_TENSOR_BYTES are refused before their storage is read."""
    monkeypatch.setattr(safe_pickle, "MAX_TENSOR_BYTES", 1 << 20)
    pkl = _ops(_state_dict({"w": _tensor("0", (512, 1024), (1024, 1))}))
    data = _torch_zip(pkl, {"0": bytes(2 << 20)}, deflate=True)
    _refused(data, r"tensors of 2097152 bytes, more than the 1048576 .*MAX_TENSOR_BYTES")


def test_a_long_binput_far_past_the_pickle_is_refused_before_allocating():
    """``N r<2**24>``: 11 bytes whose memo index makes pickle allocate 128 MiB (the issue's
    2**27 took 2.4 GB) before any error."""
    pkl = PROTO + b"N" + _put(1 << 24) + STOP
    with _Peak() as cost:
        _refused(_torch_zip(pkl, {}), "memo index 16777216")
    assert cost.peak < 4 << 20, cost.peak


def test_the_pickle_op_limit(monkeypatch):
    monkeypatch.setattr(safe_pickle, "MAX_PICKLE_OPS", 1000)
    pkl = _ops(_state_dict({"w": _tensor("0", (2, 3), (3, 1))}), (b"N" + POP) * 600)
    _refused(_torch_zip(pkl, {"0": WEIGHT.tobytes()}), "more than 1000 pickle ops")


def test_the_zip_entry_limit(monkeypatch):
    monkeypatch.setattr(safe_pickle, "MAX_ZIP_ENTRIES", 50)
    data = _one_tensor_pth(**{f"spare{i}": b"" for i in range(60)})
    _refused(data, "more than 50 entries")


@pytest.mark.parametrize(
    "size, stride, storage_bytes, match",
    [
        # stride 0: 2**22 floats over 4 bytes (the reached 1.8 GB)
        ((1 << 22,), (0,), 4, "4194304 elements over a storage of 1"),
        # stride 0 at 37 GiB, and 2**62 elements: MemoryError / ValueError tracebacks today
        ((10_000_000_000,), (0,), 4, "10000000000 elements over a storage of 1"),
        ((1 << 62,), (0,), 4, "4611686018427387904 elements over a storage of 1"),
        ((2, 2), (1, 1), 12, "4 elements over a storage of 3"),  # overlapping strides
        ((1,) * 70, (1,) * 70, 4, "70 dimensions"),
        ((2,), (-1,), 8, "negative size or stride"),
        ((3,), (1,), 8, "reaches past its storage"),
    ],
)
def test_tensor_sizes_are_checked_against_the_storage_before_allocating(
    size, stride, storage_bytes, match
):
    pkl = _ops(_state_dict({"w": _tensor("0", size, stride, numel=storage_bytes // 4)}))
    with _Peak() as cost:
        _refused(_torch_zip(pkl, {"0": bytes(storage_bytes)}), match)
    assert cost.peak < 4 << 20, cost.peak


@pytest.mark.parametrize(
    "state",
    [
        {"size": _atom((1 << 40,)), "stride": _atom((0,))},  # past every check made at REDUCE
        {"storage": _atom(5)},
        {"size": _atom("abc")},
        {"dtype": _atom("O")},
    ],
    ids=["size-after-checks", "storage", "size-a-string", "object-dtype"],
)
def test_tensor_fields_rewritten_by_a_build_step_are_refused(state):
    tensor = _tensor("0", (2, 3), (3, 1)) + _dict(state) + BUILD
    pkl = _ops(_state_dict({"w": tensor}))
    _refused(_torch_zip(pkl, {"0": WEIGHT.tobytes()}), "BUILD")


def test_allowed_functions_cannot_be_rewritten_by_a_build_step():
    """BUILD on the rebuild function itself would set attributes on gailjax's own function
    (its defaults, for every later load in the process)."""
    fn = _global("torch._utils", "_rebuild_parameter")
    slots = EMPTY_DICT + _atom("__defaults__") + _atom((1, 2)) + b"s"
    pkl = _ops(_state_dict({}), fn, b"N" + slots + b"\x86", BUILD, POP)
    _refused(_torch_zip(pkl, {}), "BUILD")


# --- the SB3 zip around them ---------------------------------------------------------------------


def test_sb3_zip_members_are_bounded_by_their_headers(tmp_path, monkeypatch):
    """The model zip's policy.pth and data are checked against their limits by the zip headers'
    sizes, before they are decompressed."""
    monkeypatch.setattr(safe_pickle, "MAX_TENSOR_BYTES", 1 << 20)
    monkeypatch.setattr(safe_pickle, "MAX_PICKLE_BYTES", 1 << 20)
    monkeypatch.setattr(safe_pickle, "MAX_JSON_BYTES", 1 << 20)
    padded = _one_tensor_pth(spare=bytes(4 << 20))
    model = _sb3_zip(tmp_path, pth=padded)
    with _Peak() as cost, pytest.raises(GailjaxError, match=r"policy.pth is 4\d+ bytes"):
        read_sb3(model)
    assert cost.peak < 2 << 20, cost.peak
    model = _sb3_zip(tmp_path, data=json.dumps({"pad": "x" * (3 << 20)}).encode())
    with pytest.raises(GailjaxError, match=r"^\S*model.zip: its 'data' entry is \d+ bytes"):
        read_sb3(model)


def test_deeply_nested_data_json_is_one_line(tmp_path):
    model = _sb3_zip(tmp_path, data=b"[" * 100_000 + b"]" * 100_000)
    with pytest.raises(GailjaxError, match=r"model.zip: its 'data' entry is not JSON"):
        read_sb3(model)


def test_a_hostile_policy_pth_through_expert_from_sb3(tmp_path):
    """The attacks reach the loader through an SB3 zip: one line naming the zip and policy.pth."""
    model = _sb3_zip(tmp_path, pth=_one_tensor_pth({"x": _shared_lists(80)}))
    with pytest.raises(GailjaxError) as info:
        read_sb3(model)
    assert str(info.value).startswith(f"{model} (policy.pth): ")
    assert "nested more than" in str(info.value)


# --- item 3: VecNormalize arrays, rebuilt by us from plain dtypes and bytes --------------------


def _np_dtype(spec: str, state: tuple | None = None, state_ops: bytes | None = None) -> bytes:
    ops = _global("numpy", "dtype") + _atom((spec, False, True)) + REDUCE
    if state_ops is not None:
        return ops + state_ops + BUILD
    if state is not None:
        ops += _atom(state) + BUILD
    return ops


def _np_array(shape, dtype_ops: bytes, raw: bytes, fortran=False) -> bytes:
    """``numpy.core.multiarray._reconstruct(ndarray, (0,), b'b')`` and its BUILD state."""
    ops = _global("numpy.core.multiarray", "_reconstruct")
    ops += MARK + _global("numpy", "ndarray") + _atom((0,)) + _atom(b"b") + TUPLE + REDUCE
    state = _atom(1) + _atom(tuple(shape)) + dtype_ops + _atom(fortran) + _atom(raw)
    return ops + MARK + state + TUPLE + BUILD


F8 = (3, "<", None, None, None, -1, -1, 0)
B16 = bytes(16)


def _vecnormalize(mean: bytes, var: bytes | None = None) -> bytes:
    """A VecNormalize pickle: obs_rms (mean, var), epsilon and clip_obs, as SB3 writes them."""
    sb3 = "stable_baselines3.common"
    rms = _global(f"{sb3}.running_mean_std", "RunningMeanStd") + EMPTY_TUPLE + NEWOBJ
    rms += _dict({"mean": mean, "var": mean if var is None else var, "count": _atom(4.0)}) + BUILD
    record = _global(f"{sb3}.vec_env.vec_normalize", "VecNormalize") + EMPTY_TUPLE + NEWOBJ
    fields = {"norm_obs": _atom(True), "obs_rms": rms, "epsilon": _atom(1e-8)}
    fields["clip_obs"] = _atom(10.0)
    return _ops(record, _dict(fields), BUILD)


def _forged_object_dtype() -> bytes:
    """A structured dtype with one object field whose state says flags 0 (no references)."""
    object_field = _np_dtype("O8", (3, "|", None, None, None, -1, -1, 63))
    fields = EMPTY_DICT + _atom("a") + MARK + object_field + _atom(0) + TUPLE + b"s"
    state = MARK + _atom(3) + _atom("|") + b"N" + _atom(("a",)) + fields + _atom(8)
    state += _atom(1) + _atom(0) + TUPLE
    return _np_dtype("V8", state_ops=state)


def test_a_forged_dtype_is_refused_not_a_segfault(tmp_path):
    """numpy trusts the flags in a dtype's pickled state: an object field declared as holding no
    references, over 16 bytes of the file, is a pointer numpy reads (SIGSEGV today); so are
    float64s whose state says they are references. Each is loaded in a child process (which
    imports only safe_pickle) that must exit cleanly with the error."""
    forged = {
        "object_field.pkl": _np_array((2,), _forged_object_dtype(), b"\x41" * 16),
        "refcounted_floats.pkl": _np_array(
            (2,), _np_dtype("f8", (3, "<", None, None, None, -1, -1, 1)), b"\x41" * 16
        ),
    }
    for name, mean in forged.items():
        (tmp_path / name).write_bytes(_vecnormalize(mean))
    child = f"""
import importlib.util, pathlib
import numpy as np
spec = importlib.util.spec_from_file_location("safe_pickle", {str(SAFE_PICKLE)!r})
module = importlib.util.module_from_spec(spec)
spec.loader.exec_module(module)
for path in sorted(pathlib.Path({str(tmp_path)!r}).glob("*.pkl")):
    try:
        record = module.read_vecnormalize(path.read_bytes(), str(path))
        mean = np.asarray(record.get("obs_rms").get("mean"), np.float64)  # as sb3.py reads it
        del record
        print("loaded", mean, flush=True)
    except module.GailjaxError as err:
        print("GailjaxError:", err, flush=True)
"""
    env = {**os.environ, "PYTHONPATH": str(SAFE_PICKLE.parents[2])}
    run = subprocess.run(
        [sys.executable, "-c", child], capture_output=True, text=True, timeout=60, env=env
    )
    assert run.returncode == 0, (run.returncode, run.stdout, run.stderr[-2000:])
    lines = run.stdout.splitlines()
    assert len(lines) == len(forged), lines
    for line, name in zip(lines, sorted(forged), strict=True):
        assert line.startswith(f"GailjaxError: {tmp_path / name}: refusing to load"), line
        assert "dtype" in line
    # and so in this process, through the model loader, where the child showed it is safe
    bad = tmp_path / "object_field.pkl"
    with pytest.raises(GailjaxError, match=f"^{bad}: refusing to load: .*dtype"):
        read_sb3(MOUNTAINCAR, vecnormalize=bad)


@pytest.mark.parametrize(
    "mean, match",
    [
        # an object dtype with numpy's own state: numpy would unpickle a list of objects
        (_np_array((2,), _np_dtype("O8", (3, "|", *[None] * 3, -1, -1, 63)), b"x" * 16), "'O8'"),
        # a plain dtype whose state claims fields, or other flags
        (_np_array((2,), _np_dtype("f8", (3, "<", None, ("a",), None, -1, -1, 0)), B16), "state"),
        (_np_array((2,), _np_dtype("f8", (3, "<", None, None, None, -1, -1, 16)), B16), "state"),
        (_np_array((2,), _np_dtype("V16", F8), bytes(32)), "'V16'"),
        # numpy's ndarray called directly, over the file's bytes
        (_global("numpy", "ndarray") + _atom(((2,), "f8", b"x" * 16)) + REDUCE, "numpy.ndarray"),
        # data shorter than the shape says, a shape of 2**62
        (_np_array((4,), _np_dtype("f8", F8), bytes(16)), "16 bytes of data for 4 elements"),
        (_np_array((1 << 62,), _np_dtype("f8", F8), bytes(16)), "elements"),
    ],
    ids=["object", "fields", "flags", "void", "ndarray-call", "short-data", "2**62"],
)
def test_vecnormalize_arrays_only_of_plain_dtypes_rebuilt_from_bytes(tmp_path, mean, match):
    bad = tmp_path / "vecnormalize.pkl"
    bad.write_bytes(_vecnormalize(mean))
    with pytest.raises(GailjaxError, match=match) as info:
        read_vecnormalize(bad.read_bytes(), str(bad))
    assert str(info.value).startswith(f"{bad}: ") and "\n" not in str(info.value)


def test_real_vecnormalize_loads_bit_identically():
    """Every array and scalar of the fixture, against numpy's own unpickling of it (a
    permissive test-only unpickler: the file is ours)."""

    class Record:
        def __init__(self, *args):
            self.state = None

        def __setstate__(self, state):
            self.state = state

    class Reference(pickle.Unpickler):
        def find_class(self, module, name):
            if module.startswith(("numpy.", "numpy")) and not module.startswith("numpy.random"):
                return super().find_class(module, name)
            return Record

    reference = Reference(io.BytesIO(VECNORMALIZE.read_bytes())).load()
    ours = read_vecnormalize(VECNORMALIZE.read_bytes(), "v.pkl")
    for name in ("mean", "var"):
        want, got = reference.state["obs_rms"].state[name], ours.get("obs_rms").get(name)
        assert got.dtype == want.dtype and got.shape == want.shape
        assert got.tobytes() == want.tobytes()
    box = ours.get("observation_space")
    want_box = reference.state["observation_space"].state
    for name in ("low", "high", "bounded_below"):
        assert box.get(name).tobytes() == want_box[name].tobytes()
        assert box.get(name).dtype == want_box[name].dtype
    assert box.get("dtype") == np.dtype("float32")
    assert ours.get("old_obs").tobytes() == reference.state["old_obs"].tobytes()
    assert ours.get("clip_obs") == 10.0 and ours.get("epsilon") == 1e-8
    assert ours.get("action_space").get("n") == 3


def test_the_vecnormalize_file_size_is_checked_before_reading(tmp_path, monkeypatch):
    monkeypatch.setattr(safe_pickle, "MAX_PICKLE_BYTES", 1 << 16)
    padded = tmp_path / "vecnormalize.pkl"
    pad = _atom(b"x" * (1 << 17)) + POP
    padded.write_bytes(VECNORMALIZE.read_bytes()[:-1] + pad + STOP)
    with pytest.raises(GailjaxError, match=f"^{padded}: .* more than the 65536 bytes"):
        read_sb3(MOUNTAINCAR, vecnormalize=padded)


def test_vecnormalize_statistics_of_different_lengths_name_the_wrong_one(tmp_path):
    """mean fits the network (2 inputs), var does not: the message is about var."""
    two, three = bytes(16), bytes(24)
    bad = tmp_path / "vecnormalize.pkl"
    bad.write_bytes(
        _vecnormalize(
            _np_array((2,), _np_dtype("f8", F8), two), _np_array((3,), _np_dtype("f8", F8), three)
        )
    )
    with pytest.raises(GailjaxError, match=r"obs_rms.var has shape \(3,\) but obs_rms.mean"):
        read_sb3(MOUNTAINCAR, vecnormalize=bad)
    bad.write_bytes(_vecnormalize(_np_array((3,), _np_dtype("f8", F8), three)))
    with pytest.raises(GailjaxError, match=r"obs_rms.mean has shape \(3,\) .* 2 inputs"):
        read_sb3(MOUNTAINCAR, vecnormalize=bad)


def test_vecnormalize_statistics_of_the_wrong_kind_are_one_line(tmp_path):
    bad = tmp_path / "vecnormalize.pkl"
    bad.write_bytes(_vecnormalize(_atom([10**400, 1.0])))  # OverflowError in float64 today
    with pytest.raises(GailjaxError, match=f"^{bad}: malformed VecNormalize statistics"):
        read_sb3(MOUNTAINCAR, vecnormalize=bad)


# --- item 9: .msgpack experts' metadata -----------------------------------------------------------


def _zoo_copy(tmp_path: Path, edit) -> Path:
    source = zoo.zoo_path("CartPole-v1")
    path = tmp_path / "cp.msgpack"
    shutil.copy(source, path)
    meta = json.loads(zoo.metadata_path(source).read_text())
    edit(meta)
    zoo.metadata_path(path).write_text(json.dumps(meta))
    return path


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda m: m.pop("network"), "no 'network'"),
        (lambda m: m["network"].update(hidden="abc"), "network.hidden"),
        (lambda m: m["network"].update(hidden=[64, "x"]), "network.hidden"),
        (lambda m: m["network"].update(n_actions="two"), "network.n_actions"),
        (lambda m: m["network"].pop("obs_offset"), "network.obs_offset"),
        (lambda m: m["network"].update(obs_scale=[1, "a"]), "network.obs_scale"),
        (lambda m: m.update(network=[1]), "'network'"),
        (lambda m: m.pop("training"), "training.seed"),
        (lambda m: m.update(env=5), "'env'"),
    ],
    ids=["no-network", "hidden-abc", "hidden-x", "n_actions", "no-obs_offset", "obs_scale",
         "network-list", "no-training", "env-int"],
)
def test_msgpack_metadata_damage_is_one_line(tmp_path, edit, match):
    path = _zoo_copy(tmp_path, edit)
    with pytest.raises(GailjaxError, match=match) as info:
        zoo.load(path)
    message = str(info.value)
    assert "cp.json" in message and "\n" not in message


def test_td3_msgpack_metadata_damage_is_one_line(tmp_path):
    source = zoo.zoo_path("Pendulum-v1")
    path = tmp_path / "pd.msgpack"
    shutil.copy(source, path)
    meta = json.loads(zoo.metadata_path(source).read_text())
    meta["network"]["hidden"] = "abc"
    zoo.metadata_path(path).write_text(json.dumps(meta))
    with pytest.raises(GailjaxError, match=r"pd.json: network.hidden"):
        zoo.load(path)
    meta["network"]["hidden"] = [64, 64]
    meta["network"].pop("action_low")
    zoo.metadata_path(path).write_text(json.dumps(meta))
    with pytest.raises(GailjaxError, match=r"pd.json: network.action_low"):
        zoo.load(path)


# --- fuzz: random op streams and mutations of real pickles ---------------------------------------

_FIXTURE_PKL = zipfile.ZipFile(
    io.BytesIO(zipfile.ZipFile(DATA / "ppo_cartpole.zip").read("policy.pth"))
)
_PKL_NAME = next(n for n in _FIXTURE_PKL.namelist() if n.endswith("/data.pkl"))
_PKL = _FIXTURE_PKL.read(_PKL_NAME)
_STORAGES = {
    n.rsplit("/", 1)[1]: _FIXTURE_PKL.read(n) for n in _FIXTURE_PKL.namelist() if "/data/" in n
}
_OPCODES = [op.code.encode("latin-1") for op in pickletools.opcodes]
_FRAGMENTS = [
    _global("torch._utils", "_rebuild_tensor_v2"),
    _global("collections", "OrderedDict"),
    _global("torch", "FloatStorage"),
    _global("numpy", "dtype"),
    _global("numpy", "ndarray"),
    _global("numpy.core.multiarray", "_reconstruct"),
    _global("numpy.core.multiarray", "scalar"),
    _global("stable_baselines3.common.running_mean_std", "RunningMeanStd"),
    _atom("storage"),
    _atom("0"),
    _atom((2, 3)),
    _atom((3, 1)),
    _atom(1 << 40),
    _atom("f8"),
    _atom(b"\x00" * 16),
    _put(1),
    _get(1),
    _put(1 << 24),
]


def _check_outcome(load, data: bytes, budget_bytes: int = 64 << 20):
    """``load(data)`` is a result or one GailjaxError line, within 5 s and ``budget_bytes``."""
    with _Peak() as cost:
        try:
            result = load(data)
        except GailjaxError as err:
            assert "\n" not in str(err)
            result = None
    assert cost.seconds < 5 and cost.peak < budget_bytes, (cost.seconds, cost.peak)
    return result


def _torch_zip_load(pkl: bytes):
    return read_torch_state(_torch_zip(pkl, _STORAGES), "p")


def _check_state(state):
    if state is not None:
        assert all(isinstance(k, str) and isinstance(v, np.ndarray) for k, v in state.items())


def _check_record(record):
    assert record is None or isinstance(record, Inert)


_PART = st.one_of(st.sampled_from(_OPCODES), st.sampled_from(_FRAGMENTS), st.binary(max_size=9))


@settings(max_examples=60, deadline=None, suppress_health_check=list(HealthCheck))
@given(st.lists(_PART, max_size=40))
@example([b"N", _put(1 << 24)])  # the issue's `N r<2**27>`, smaller: 128 MiB of memo today
@example([_shared_lists(40)])  # 2^40 paths through shared lists
def test_fuzz_random_op_streams(parts):
    """Pickles of random ops, real names, memo ops and bytes (at most 4 KB), with and without
    STOP, through both torch layouts and the VecNormalize reader."""
    body = b"".join(parts)[:4096]
    for pkl in (PROTO + body + STOP, PROTO + body):
        _check_state(_check_outcome(_torch_zip_load, pkl))
        _check_state(_check_outcome(lambda d: read_torch_state(d, "p"), pkl))  # legacy layout
        _check_record(_check_outcome(lambda d: read_vecnormalize(d, "v"), pkl))


@settings(max_examples=60, deadline=None, suppress_health_check=list(HealthCheck))
@given(
    st.lists(
        st.tuples(
            st.integers(0, 1 << 16), st.integers(0, 255), st.sampled_from(["set", "insert", "cut"])
        ),
        min_size=1,
        max_size=6,
    ),
    st.booleans(),
)
def test_fuzz_mutations_of_real_pickles(edits, vecnormalize):
    """A real data.pkl (over its real storages) or vecnormalize.pkl with bytes set, inserted or
    cut: each must still be a load or one error line, within the time and memory bound."""
    data = bytearray(VECNORMALIZE.read_bytes() if vecnormalize else _PKL)
    for where, byte, how in edits:
        where %= len(data)
        if how == "set":
            data[where] = byte
        elif how == "insert":
            data[where:where] = bytes([byte])
        else:
            del data[where]
    if vecnormalize:
        _check_record(_check_outcome(lambda d: read_vecnormalize(d, "v"), bytes(data)))
    else:
        _check_state(_check_outcome(_torch_zip_load, bytes(data)))



@pytest.mark.parametrize(
    "size, stride",
    [((1, 4), (2**70, 1)), ((0, 2**62), (1, 1))],
    ids=["stride of a size-1 dimension", "size beside a 0"],
)
def test_a_size_or_stride_that_drops_out_of_the_products_is_still_bounded(size, stride):
    # both drop out of a tensor's reach and element count, and numpy's as_strided then
    # overflowed with a traceback
    storage = safe_pickle._StorageRef("0", "float32")
    tensor = safe_pickle._PendingTensor(storage, 0, size, stride, "float32")
    with pytest.raises(GailjaxError, match="size, stride or offset is above"):
        safe_pickle._check_tensors([tensor], {"0": 16}, "policy.pth")


def test_zip_and_json_damage_beyond_bad_zip_is_one_line(tmp_path):
    # a corrupt deflate stream (zlib.error) and an integer of 5000 digits (a ValueError that is
    # no JSONDecodeError) escaped as tracebacks
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("data", b"x" * 4096)
    raw = bytearray(buffer.getvalue())
    start = 30 + len("data")  # the member's compressed bytes follow its local header
    raw[start : start + 16] = b"\xff" * 16
    with safe_pickle.open_zip(io.BytesIO(bytes(raw)), "m.zip") as archive:
        with pytest.raises(GailjaxError, match="m.zip: its data entry cannot be read"):
            safe_pickle.read_member(archive, "data", 1 << 20, "m.zip", "data entry")
    from gailjax.files import read_json

    path = tmp_path / "results.json"
    path.write_text("[" + "1" * 5000 + "]")
    with pytest.raises(GailjaxError, match="is not valid JSON"):
        read_json(path, "RESULTS_DIR")
