"""Restricted loading of the pickles the converters read (templates.pkl, PyTorch checkpoints).

A pickle names the functions it calls (its globals); an unrestricted pickle.load or torch.load calls
them, so a file whose __reduce__ says os.system runs a command. Here every global goes through an
allowlist: numpy array and scalar reconstruction, collections.OrderedDict, set/frozenset, latin-1 bytes
(protocol 2) and, for checkpoints, PyTorch's tensor/parameter rebuild functions and storage types.
Anything else is refused before it is called (RefusedGlobal, naming module.name), and the loaded data is
checked to hold only dicts, lists, tuples, strings, numbers, arrays and tensors (check_plain).

PyTorch checkpoints: a zip archive (PyTorch >= 1.6) first has its data.pkl scanned for globals (the
refusal names the first one outside the allowlist; nothing is unpickled), then is loaded with
torch.load(weights_only=True) where the installed torch has it, else (or when that reader lacks an
opcode: PyTorch 1.13's cannot read floats) with this module's restricted unpickler, which reads the
storages (archive/data/<key>) itself. A legacy (pre-1.6, not zip) checkpoint needs weights_only.
A TorchScript archive is refused (it holds code). A damaged file gives UnreadableFile.
`trust=True` is the opt-out: the unrestricted pickle.load / torch.load, for files the user trusts.

Errors are LoadError subclasses whose str() is one line meant to follow "error: FILE: ".
"""
import _compat_pickle
import collections
import inspect
import io
import pickle
import pickletools
import re
import zipfile

TRUST_HINT = "pass --trust only for files you trust"
TRUST_HELP = ("load the file with the unrestricted pickle loader. WARNING: unpickling runs any code the file "
              "names: use this only for files from a source you trust.")


class LoadError(Exception):
    """A file refused or not readable; str() is one line (without the file name)."""


class RefusedGlobal(LoadError, pickle.UnpicklingError):
    def __init__(self, name):
        self.name = name
        super().__init__("refuses to unpickle %s (code could run); %s" % (name, TRUST_HINT))


class UnreadableFile(LoadError):
    pass


class UnexpectedData(LoadError):
    pass


# ---------------------------------------------------------------------------------------------------
# Allowlists


def _latin1_encode(text, encoding="latin1"):
    """_codecs.encode as protocol-2 pickles use it for bytes (str, 'latin1'), and nothing else."""
    if not isinstance(text, str) or str(encoding).lower().replace("-", "").replace("_", "") not in (
            "latin1", "iso88591"):
        raise RefusedGlobal("_codecs.encode with encoding %r" % (encoding,))
    return text.encode("latin1")


def _numpy_globals():
    import numpy as np
    try:
        from numpy._core import multiarray  # numpy >= 2
    except ImportError:
        from numpy.core import multiarray

    def dtype(*args, **kwargs):
        d = np.dtype(*args, **kwargs)
        if d.hasobject:  # an object array would unpickle more objects: refused outright
            raise RefusedGlobal("numpy.dtype of Python objects (%s)" % (args[0] if args else d))
        return d

    found = {"_reconstruct": multiarray._reconstruct, "scalar": multiarray.scalar}
    table = {}
    for mod in ("numpy.core.multiarray", "numpy._core.multiarray"):
        for name, fn in found.items():
            table[mod + "." + name] = fn
    table["numpy.ndarray"] = np.ndarray
    table["numpy.dtype"] = dtype
    return table


def _plain_globals():
    return {
        "collections.OrderedDict": collections.OrderedDict,
        "builtins.set": set, "builtins.frozenset": frozenset,
        "_codecs.encode": _latin1_encode,
    }


# Storage type names (torch.<Name>, torch.cuda.<Name>) -> (numpy dtype, torch dtype name).
STORAGES = {
    "FloatStorage": ("<f4", "float32"), "DoubleStorage": ("<f8", "float64"), "HalfStorage": ("<f2", "float16"),
    "BFloat16Storage": ("<i2", "bfloat16"), "LongStorage": ("<i8", "int64"), "IntStorage": ("<i4", "int32"),
    "ShortStorage": ("<i2", "int16"), "CharStorage": ("i1", "int8"), "ByteStorage": ("u1", "uint8"),
    "BoolStorage": ("u1", "bool"), "ComplexFloatStorage": ("<c8", "complex64"),
    "ComplexDoubleStorage": ("<c16", "complex128"),
}
TORCH_REBUILD = ("_rebuild_tensor", "_rebuild_tensor_v2", "_rebuild_parameter", "_rebuild_parameter_with_state")


def torch_global_allowed(full):
    """Whether a checkpoint's data.pkl may name this global (the scan; the loaders enforce their own)."""
    if full in _plain_globals() or full in ("numpy.ndarray", "numpy.dtype") or re.fullmatch(
            r"numpy\.(_core|core)\.multiarray\.(_reconstruct|scalar)", full):
        return True
    m = re.fullmatch(r"torch\.(?:cuda\.)?(\w+Storage)", full)
    if m and m.group(1) in STORAGES:
        return True
    return full in ["torch._utils." + f for f in TORCH_REBUILD] + [
        "torch.storage.UntypedStorage", "torch.storage._UntypedStorage", "torch.Size"]


# ---------------------------------------------------------------------------------------------------
# The restricted unpickler


def py3_name(module, name):
    """module.name with Python 2's names mapped to Python 3's, as pickle's own find_class does
    (__builtin__.eval -> builtins.eval)."""
    if (module, name) in _compat_pickle.NAME_MAPPING:
        module, name = _compat_pickle.NAME_MAPPING[(module, name)]
    elif module in _compat_pickle.IMPORT_MAPPING:
        module = _compat_pickle.IMPORT_MAPPING[module]
    return "%s.%s" % (module, name)


class RestrictedUnpickler(pickle.Unpickler):
    """pickle.Unpickler whose find_class returns only what `allowed` (full name -> object) maps."""

    def __init__(self, file, allowed, **kwargs):
        super().__init__(file, **kwargs)
        self._allowed = allowed

    def find_class(self, module, name):
        full = py3_name(module, name)
        if full not in self._allowed:
            raise RefusedGlobal(full)
        return self._allowed[full]

    def persistent_load(self, pid):
        raise RefusedGlobal("a persistent id %r (only PyTorch storages are allowed)" % (pid,))


def _reason(e):
    """One line for an exception from a damaged file: its type and the first line of its message."""
    text = str(e).strip().splitlines()[0] if str(e).strip() else ""
    if "INTERNAL ASSERT FAILED" in text:  # PyTorch's own checks on a damaged file, not a PyTorch bug
        text = "PyTorch's reader found inconsistent data"
    text = re.sub(r";? *please report a bug to PyTorch\.?", "", text)
    if len(text) > 200:
        text = text[:200] + "..."
    return "%s: %s" % (type(e).__name__, text) if text else type(e).__name__


def load_pickle(path, encoding="latin1", trust=False):
    """A plain pickle (e.g. templates.pkl) with numpy arrays and plain containers only."""
    try:
        with open(path, "rb") as f:
            if trust:
                return pickle.load(f, encoding=encoding)
            allowed = dict(_plain_globals(), **_numpy_globals())
            data = RestrictedUnpickler(f, allowed, encoding=encoding).load()
    except LoadError:
        raise
    except FileNotFoundError:
        raise UnreadableFile("no such file")
    except Exception as e:  # noqa: BLE001 - pickle raises many kinds for damaged input
        raise UnreadableFile("not a readable pickle (%s)" % _reason(e))
    check_plain(data)
    return data


def check_plain(data, allow_tensors=False):
    """Raises UnexpectedData unless data holds only containers, strings, numbers, arrays (and tensors)."""
    import numpy as np
    torch = None
    if allow_tensors:
        import torch
    stack, seen = [(data, "top level")], set()
    while stack:
        obj, where = stack.pop()
        if id(obj) in seen:
            continue
        seen.add(id(obj))
        if obj is None or type(obj) in (bool, int, float, complex, str, bytes):
            continue
        if type(obj) in (dict, collections.OrderedDict):
            for k, v in obj.items():
                stack.append((k, "a key in %s" % where))
                stack.append((v, "%s[%r]" % (where, k) if where != "top level" else "[%r]" % (k,)))
        elif type(obj) in (list, tuple, set, frozenset):
            stack.extend((v, "%s[%d]" % (where, i)) for i, v in enumerate(obj))
        elif type(obj) is np.ndarray or isinstance(obj, np.generic):
            if obj.dtype.hasobject:
                raise UnexpectedData("%s: an array of Python objects" % where)
        elif torch is not None and (isinstance(obj, (torch.Tensor, torch.dtype, torch.device))
                                    or type(obj) is torch.Size):
            continue
        else:
            raise UnexpectedData("%s: unexpected %s.%s object (only dicts, lists, numbers, strings, arrays "
                                 "and tensors are read)" % (where, type(obj).__module__, type(obj).__qualname__))


# ---------------------------------------------------------------------------------------------------
# PyTorch checkpoints


STRING_OPS = {"STRING", "BINSTRING", "SHORT_BINSTRING", "UNICODE", "BINUNICODE", "SHORT_BINUNICODE",
              "BINUNICODE8"}


def scan_globals(stream, allowed):
    """Walks one pickle's opcodes (pickletools.genops: nothing is executed) and returns the first global
    that `allowed(full_name)` refuses, or None. Raises ValueError for a malformed pickle (checked to its
    STOP opcode, so a damaged file is called damaged rather than refused)."""
    memo, pushed = {}, []  # pushed: the recent values, a string or None (anything else)
    refused = None
    for op, arg, _ in pickletools.genops(stream):
        name, full = op.name, None
        if name in ("GLOBAL", "INST"):
            full = py3_name(*arg.split(" ", 1)) if " " in arg else arg
        elif name == "STACK_GLOBAL":
            if len(pushed) < 2 or not isinstance(pushed[-1], str) or not isinstance(pushed[-2], str):
                full = "a global built from computed names (STACK_GLOBAL)"
            else:
                full = py3_name(pushed[-2], pushed[-1])
        elif name in ("EXT1", "EXT2", "EXT4"):
            full = "a global from the copyreg extension registry (%s %s)" % (name, arg)
        if full is not None:
            if refused is None and not allowed(full):
                refused = full
            pushed.append(None)
        elif name in STRING_OPS:
            pushed.append(arg if isinstance(arg, str) else arg.decode("latin1"))
        elif name == "MEMOIZE":
            memo[len(memo)] = pushed[-1] if pushed else None
        elif name in ("PUT", "BINPUT", "LONG_BINPUT"):
            memo[arg] = pushed[-1] if pushed else None
        elif name in ("GET", "BINGET", "LONG_BINGET"):
            pushed.append(memo.get(arg))
        elif name != "FRAME":
            pushed.append(None)
        del pushed[:-2]
    return refused


LEGACY_MAGIC = 0x1950a86a20f9469cfc6c  # torch.serialization.MAGIC_NUMBER, the first pickle of the legacy format


def _is_legacy(f):
    """Whether f starts like torch.save's legacy format (the magic-number pickle) or its older tar form."""
    try:
        values = [arg for op, arg, _ in pickletools.genops(f) if op.name in ("LONG1", "LONG4", "INT", "LONG")]
        if values == [LEGACY_MAGIC]:
            return True
    except ValueError:
        pass
    f.seek(0)
    import tarfile
    try:
        with tarfile.open(fileobj=f, mode="r:") as tar:
            return "pickle" in tar.getnames()
    except (tarfile.TarError, OSError, EOFError):
        return False


def _zip_layout(zf):
    """(prefix, data.pkl name) of a PyTorch zip checkpoint; raises UnreadableFile otherwise."""
    names = zf.namelist()
    if not names:
        raise UnreadableFile("not a readable PyTorch checkpoint (an empty zip archive)")
    prefix = names[0].split("/")[0]
    if prefix + "/constants.pkl" in names or any(n.startswith(prefix + "/code/") for n in names):
        raise UnreadableFile("a TorchScript archive (it holds code), not a checkpoint of tensors; " + TRUST_HINT)
    if prefix + "/data.pkl" not in names:
        raise UnreadableFile("not a readable PyTorch checkpoint (no %s/data.pkl in the zip archive)" % prefix)
    return prefix, prefix + "/data.pkl"


def _weights_only_supported(torch):
    try:
        return "weights_only" in inspect.signature(torch.load).parameters
    except (TypeError, ValueError):
        return False


class _StorageType:
    def __init__(self, name):
        self.name = name
        self.np_dtype, self.torch_dtype = STORAGES.get(name, ("u1", "uint8"))


def _torch_zip_load(zf, prefix, pkl):
    """The restricted unpickler for PyTorch's zip format: storages read from PREFIX/data/<key>."""
    import numpy as np
    import torch
    storages = {}

    def storage(pid):
        if not (isinstance(pid, tuple) and len(pid) == 5 and pid[0] in ("storage", b"storage")
                and isinstance(pid[1], _StorageType)):
            raise UnreadableFile("not a readable PyTorch checkpoint (data.pkl: unexpected persistent id %.80r)"
                                 % (pid,))
        stype, key, numel = pid[1], str(pid[2]), pid[4]  # pid[3]: the device, always read to the CPU
        if key not in storages:
            if not re.fullmatch(r"\w+", key) or type(numel) is not int or numel < 0:
                raise UnreadableFile("not a readable PyTorch checkpoint (storage %.40r of %r elements)"
                                     % (key, numel))
            record = "%s/data/%s" % (prefix, key)
            try:
                size = zf.getinfo(record).file_size
            except KeyError:
                raise UnreadableFile("not a readable PyTorch checkpoint (no %s in the archive)" % record)
            itemsize = np.dtype(stype.np_dtype).itemsize
            if stype.name == "UntypedStorage":  # numel counts bytes
                itemsize = 1
            if size != numel * itemsize:
                raise UnreadableFile("not a readable PyTorch checkpoint (data/%s holds %d bytes, data.pkl says "
                                     "%d x %d)" % (key, size, numel, itemsize))
            flat = torch.from_numpy(np.frombuffer(zf.read(record), dtype=stype.np_dtype).copy())
            if stype.torch_dtype == "bfloat16":
                flat = flat.view(torch.int16).view(torch.bfloat16)
            elif stype.torch_dtype == "bool":
                flat = flat.to(torch.bool)
            storages[key] = flat
        return storages[key]

    def rebuild(flat, offset, size, stride, *rest):
        if not (type(offset) is int and isinstance(size, tuple) and isinstance(stride, tuple)
                and len(size) == len(stride) and all(type(v) is int and v >= 0 for v in size + stride)
                and offset >= 0 and isinstance(flat, torch.Tensor)):
            raise UnreadableFile("not a readable PyTorch checkpoint (a tensor of size %.60r stride %.60r)"
                                 % (size, stride))
        end = offset + sum((n - 1) * s for n, s in zip(size, stride)) if all(size) else offset - 1
        if end >= flat.numel():
            raise UnreadableFile("not a readable PyTorch checkpoint (a tensor of size %s past its storage of %d)"
                                 % (list(size), flat.numel()))
        return flat.as_strided(size, stride, offset)

    def parameter(data, requires_grad=False, *rest):
        if not isinstance(data, torch.Tensor):
            raise UnreadableFile("not a readable PyTorch checkpoint (a parameter of %s)" % type(data).__name__)
        return data

    allowed = dict(_plain_globals(), **_numpy_globals())
    allowed.update({"torch._utils._rebuild_tensor": rebuild, "torch._utils._rebuild_tensor_v2": rebuild,
                    "torch._utils._rebuild_parameter": parameter,
                    "torch._utils._rebuild_parameter_with_state": parameter,
                    "torch.Size": lambda *a: tuple(*a)})
    for name in STORAGES:
        allowed["torch." + name] = allowed["torch.cuda." + name] = _StorageType(name)
    for name in ("torch.storage.UntypedStorage", "torch.storage._UntypedStorage"):
        allowed[name] = _StorageType("UntypedStorage")

    class Unpickler(RestrictedUnpickler):
        def persistent_load(self, pid):
            return storage(pid)

    return Unpickler(io.BytesIO(zf.read(pkl)), allowed, encoding="utf-8").load()


def _refused_by_torch(e):
    m = re.search(r"Unsupported (?:class|global: GLOBAL) ([\w.]+)", str(e))
    return m.group(1) if m else None


def load_torch(path, trust=False, weights_only=None):
    """A PyTorch checkpoint, restricted to tensors and plain data unless trust. weights_only=None uses
    torch.load(weights_only=True) when the installed torch has it; False forces the restricted unpickler."""
    import torch
    has_weights_only = _weights_only_supported(torch)
    if trust:
        kwargs = {"weights_only": False} if has_weights_only else {}
        try:
            return torch.load(path, map_location="cpu", **kwargs)
        except FileNotFoundError:
            raise UnreadableFile("no such file")
        except Exception as e:  # noqa: BLE001
            raise UnreadableFile("not a readable PyTorch checkpoint (%s)" % _reason(e))
    if weights_only is None:
        weights_only = has_weights_only
    try:
        is_zip = zipfile.is_zipfile(path)
        with open(path, "rb") as f:
            if is_zip:
                with zipfile.ZipFile(f) as zf:
                    prefix, pkl = _zip_layout(zf)
                    refused = scan_globals(io.BytesIO(zf.read(pkl)), torch_global_allowed)
                    if refused:
                        raise RefusedGlobal(refused)
                    if not weights_only:
                        data = _torch_zip_load(zf, prefix, pkl)
                        check_plain(data, allow_tensors=True)
                        return data
            else:
                if not _is_legacy(f):
                    raise UnreadableFile("not a readable PyTorch checkpoint (neither a zip archive nor PyTorch's "
                                         "legacy format)")
                # Legacy format: a few pickles back to back (magic, protocol, sys info, the object, keys).
                f.seek(0)
                for _ in range(5):
                    try:
                        refused = scan_globals(f, torch_global_allowed)
                    except ValueError:
                        break  # not a pickle here (tar, raw storage bytes)
                    if refused:
                        raise RefusedGlobal(refused)
                if not weights_only:
                    raise UnreadableFile("a legacy (pre-1.6, not zip) checkpoint, which this PyTorch cannot load "
                                         "without unpickling everything; " + TRUST_HINT)
        try:
            data = torch.load(path, map_location="cpu", weights_only=True)
        except pickle.UnpicklingError as e:
            name = _refused_by_torch(e)
            if name and not torch_global_allowed(name):
                raise RefusedGlobal(name)
            if not is_zip:
                raise UnreadableFile("a legacy (pre-1.6, not zip) checkpoint that PyTorch's weights-only reader "
                                     "cannot read (%s); %s" % (str(e).split("error: ")[-1][:200], TRUST_HINT))
            # torch's weights-only reader lacks an opcode or a global this module allows (1.13: floats,
            # numpy scalars): the restricted unpickler reads the same archive.
            with zipfile.ZipFile(path) as zf:
                data = _torch_zip_load(zf, prefix, pkl)
        check_plain(data, allow_tensors=True)
        return data
    except LoadError:
        raise
    except FileNotFoundError:
        raise UnreadableFile("no such file")
    except Exception as e:  # noqa: BLE001 - zip, pickle and PyTorch errors of a damaged file
        raise UnreadableFile("not a readable PyTorch checkpoint (%s)" % _reason(e))
