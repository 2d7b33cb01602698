"""Restricted loading of the pickles the converters read (templates.pkl, PyTorch checkpoints).

A pickle names the functions it calls (its globals); an unrestricted pickle.load or torch.load calls
them, so a file whose __reduce__ says os.system runs a command. Here every global goes through an
allowlist: numpy array and scalar reconstruction, collections.OrderedDict, set/frozenset, latin-1 bytes
(protocol 2) and, for checkpoints, PyTorch's tensor/parameter rebuild functions and storage types.
Anything else is refused before it is called (RefusedGlobal, naming module.name), and the loaded data is
checked to hold only dicts, lists, tuples, strings, numbers, arrays and tensors (check_plain).

PyTorch checkpoints are never given to torch.load unless trust (torch < 2.6 hands a TorchScript archive
to torch.jit.load even with weights_only=True, CVE-2025-32434). A zip archive (PyTorch >= 1.6) must be
laid out exactly as torch.save writes it (entries from offset 0, nothing unlisted, no offset that
Python's zipfile would have to correct: otherwise another zip reader could see other entries) and hold
no TorchScript parts (code/, constants.pkl, *.debug_pkl); its data.pkl is scanned for globals (the
refusal names the first one outside the allowlist; nothing is unpickled), then read by this module's
restricted unpickler, which reads the storages (archive/data/<key>) itself. A legacy (pre-1.6, not zip)
checkpoint is read the same way (its storages follow the pickles). A damaged file gives UnreadableFile.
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


def _numpy_globals(limit=None):
    """numpy's reconstruction functions; arrays declared larger than `limit` bytes (the file's size: their
    data must be in the file) are refused before anything is allocated."""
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

    def check_size(shape, of):
        dims = (shape,) if isinstance(shape, (int, np.integer)) else tuple(shape)
        count = 1
        for n in dims:
            count *= max(int(n), 0)
        nbytes = count * np.dtype(of).itemsize
        if limit is not None and nbytes > limit:
            raise UnreadableFile("an array of shape %s (%d bytes) is declared in a file of %d bytes"
                                 % (list(dims), nbytes, limit))

    def ndarray(shape, dtype=float, buffer=None, offset=0, strides=None, order=None):
        """numpy.ndarray called by the pickle: never uninitialized memory."""
        if buffer is None:
            check_size(shape, dtype)
            return np.zeros(shape, dtype, order=order or "C")
        return np.ndarray(shape, dtype, buffer, offset, strides, order)

    def reconstruct(cls, shape, of):
        if cls is not ndarray:
            raise RefusedGlobal("numpy _reconstruct of %.60r" % (cls,))
        check_size(shape, of)
        return multiarray._reconstruct(np.ndarray, shape, of)

    found = {"_reconstruct": reconstruct, "scalar": multiarray.scalar}
    table = {}
    for mod in ("numpy.core.multiarray", "numpy._core.multiarray"):
        for name, fn in found.items():
            table[mod + "." + name] = fn
    table["numpy.ndarray"] = ndarray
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
            f.seek(0, 2)
            allowed = dict(_plain_globals(), **_numpy_globals(limit=f.tell()))
            f.seek(0)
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


TORCHSCRIPT_PART = re.compile(r"(^|/)code/|(^|/)constants\.pkl$|\.debug_pkl$")  # code, not weights


def _check_zip_structure(f, zf):
    """Refuses an archive that another zip reader could read differently from Python's zipfile (which is
    what the restricted loader uses): data before the first entry or between entries, a central
    directory that is not where the end record says (zipfile silently corrects such offsets; PyTorch's
    miniz does not), local headers whose names disagree with the central directory, duplicate names,
    or anything after the end record. A checkpoint torch.save writes is exactly: entries from offset 0,
    the central directory, (zip64 end record and locator,) the end record."""
    import struct

    def bad(what):
        return UnreadableFile("not a readable PyTorch checkpoint (%s: the zip archive could be read "
                              "differently by another reader)" % what)

    f.seek(0, 2)
    file_size = f.tell()
    f.seek(0)
    if f.read(4) != b"PK\x03\x04":
        raise bad("data before the first zip entry")
    f.seek(0)
    endrec = zipfile._EndRecData(f)
    if not endrec:
        raise bad("no zip end record")
    concat = zf.start_dir - endrec[zipfile._ECD_OFFSET]
    if concat:
        raise bad("the central directory is %d bytes away from where the end record says" % concat)
    tail = endrec[zipfile._ECD_SIZE] + 22 + len(endrec[zipfile._ECD_COMMENT])
    if endrec[zipfile._ECD_SIGNATURE] == zipfile.stringEndArchive64:
        tail += zipfile.sizeEndCentDir64 + zipfile.sizeEndCentDir64Locator
    if zf.start_dir + tail != file_size:
        raise bad("%d unexpected bytes around the central directory" % (file_size - zf.start_dir - tail))
    names = zf.namelist()
    if len(set(names)) != len(names):
        raise bad("duplicate entry names")
    pos = 0
    for info in sorted(zf.infolist(), key=lambda i: i.header_offset):
        if info.header_offset != pos:
            raise bad("%d unlisted bytes before entry %r" % (info.header_offset - pos, info.filename))
        f.seek(pos)
        head = f.read(30)
        if info.compress_type != zipfile.ZIP_STORED:  # torch.save stores; a compressed entry could be a bomb
            raise UnreadableFile("not a readable PyTorch checkpoint (entry %r is compressed)" % info.filename)
        if len(head) != 30 or head[:4] != b"PK\x03\x04":
            raise bad("no local header for entry %r" % info.filename)
        nlen, xlen = struct.unpack("<HH", head[26:30])
        raw_name = f.read(nlen)
        if raw_name.decode("utf-8" if info.flag_bits & 0x800 else "cp437", "replace") != info.orig_filename:
            raise bad("entry %r is named %r in its local header" % (info.filename, raw_name[:80]))
        pos += 30 + nlen + xlen + info.compress_size
        if info.flag_bits & 0x08:  # a data descriptor follows the data (PyTorch's writer uses them)
            f.seek(pos)
            desc = f.read(24)
            skip = 4 if desc[:4] == b"PK\x07\x08" else 0
            for width, fmt in ((12, "<III"), (20, "<IQQ")):
                if len(desc) >= skip + width and struct.unpack(fmt, desc[skip:skip + width]) == (
                        info.CRC, info.compress_size, info.file_size):
                    pos += skip + width
                    break
            else:
                raise bad("a damaged data descriptor after entry %r" % info.filename)
    if pos != zf.start_dir:
        raise bad("%d unlisted bytes before the central directory" % (zf.start_dir - pos))


def _zip_layout(zf):
    """(prefix, data.pkl name) of a PyTorch zip checkpoint; raises UnreadableFile otherwise."""
    names = zf.namelist()
    if not names:
        raise UnreadableFile("not a readable PyTorch checkpoint (an empty zip archive)")
    if any(TORCHSCRIPT_PART.search(n) for n in names):
        raise UnreadableFile("a TorchScript archive (it holds code), not a checkpoint of tensors; " + TRUST_HINT)
    prefix = names[0].split("/")[0]
    if any(n.split("/")[0] != prefix or "/" not in n for n in names):
        raise UnreadableFile("not a readable PyTorch checkpoint (the zip archive has entries outside %s/)" % prefix)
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


class _Pending:
    """A storage of a legacy checkpoint before its bytes are read (the first of two passes)."""


def _torch_unpickle(data, storage):
    """The restricted unpickler for a checkpoint's object pickle: `storage(stype, key, numel)` gives the
    flat tensor of a persistent id (or a _Pending, whose tensors unpickle as None)."""
    import torch

    def persistent(pid):
        if not (isinstance(pid, tuple) and len(pid) in (5, 6) and pid[0] in ("storage", b"storage")
                and isinstance(pid[1], _StorageType)):
            raise UnreadableFile("not a readable PyTorch checkpoint (data.pkl: unexpected persistent id %.80r)"
                                 % (pid,))
        if len(pid) == 6 and pid[5] is not None:
            raise UnreadableFile("not a readable PyTorch checkpoint (a storage view of pre-1.0 PyTorch); "
                                 + TRUST_HINT)
        stype, key, numel = pid[1], str(pid[2]), pid[4]  # pid[3]: the device, always read to the CPU
        if not re.fullmatch(r"\w+", key) or type(numel) is not int or numel < 0:
            raise UnreadableFile("not a readable PyTorch checkpoint (storage %.40r of %r elements)" % (key, numel))
        return storage(stype, key, numel)

    def rebuild(flat, offset, size, stride, *rest):
        if not (type(offset) is int and isinstance(size, tuple) and isinstance(stride, tuple)
                and len(size) == len(stride) and all(type(v) is int and v >= 0 for v in size + stride)
                and offset >= 0 and isinstance(flat, (torch.Tensor, _Pending))):
            raise UnreadableFile("not a readable PyTorch checkpoint (a tensor of size %.60r stride %.60r)"
                                 % (size, stride))
        if isinstance(flat, _Pending):
            return None
        end = offset + sum((n - 1) * s for n, s in zip(size, stride)) if all(size) else offset - 1
        if end >= flat.numel():
            raise UnreadableFile("not a readable PyTorch checkpoint (a tensor of size %s past its storage of %d)"
                                 % (list(size), flat.numel()))
        return flat.as_strided(size, stride, offset)

    def parameter(data, requires_grad=False, *rest):
        if not isinstance(data, torch.Tensor) and data is not None:
            raise UnreadableFile("not a readable PyTorch checkpoint (a parameter of %s)" % type(data).__name__)
        return data

    allowed = dict(_plain_globals(), **_numpy_globals(limit=len(data)))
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
            return persistent(pid)

    return Unpickler(io.BytesIO(data), allowed, encoding="utf-8").load()


def _flat_tensor(stype, raw):
    import numpy as np
    import torch
    flat = torch.from_numpy(np.frombuffer(raw, dtype=stype.np_dtype).copy())
    if stype.torch_dtype == "bfloat16":
        flat = flat.view(torch.int16).view(torch.bfloat16)
    elif stype.torch_dtype == "bool":
        flat = flat.to(torch.bool)
    return flat


def _itemsize(stype):
    import numpy as np
    return 1 if stype.name == "UntypedStorage" else np.dtype(stype.np_dtype).itemsize  # untyped: numel = bytes


def _torch_zip_load(zf, prefix, pkl):
    """PyTorch's zip format: data.pkl, its storages read from PREFIX/data/<key>."""
    storages = {}

    def storage(stype, key, numel):
        if key not in storages:
            record = "%s/data/%s" % (prefix, key)
            try:
                size = zf.getinfo(record).file_size
            except KeyError:
                raise UnreadableFile("not a readable PyTorch checkpoint (no %s in the archive)" % record)
            if size != numel * _itemsize(stype):
                raise UnreadableFile("not a readable PyTorch checkpoint (data/%s holds %d bytes, data.pkl says "
                                     "%d x %d)" % (key, size, numel, _itemsize(stype)))
            storages[key] = _flat_tensor(stype, zf.read(record))
        return storages[key]

    return _torch_unpickle(zf.read(pkl), storage)


def _torch_legacy_load(f):
    """PyTorch's legacy (pre-1.6, not zip) format: pickles of the magic number, the protocol version and
    the system info, the object pickle, the list of storage keys, then each storage as its element count
    (int64) and raw little endian bytes. The object pickle is read twice: once to learn the storages'
    types and sizes, once with the storages."""
    import struct
    f.seek(0, 2)
    file_size = f.tell()
    f.seek(0)
    plain = _plain_globals()
    header = [RestrictedUnpickler(f, plain).load() for _ in range(3)]
    if header[0] != LEGACY_MAGIC or header[1] != 1001 or not isinstance(header[2], dict):
        raise UnreadableFile("not a readable PyTorch checkpoint (a legacy header %.80r)" % (header,))
    if not header[2].get("little_endian", True):
        raise UnreadableFile("not a readable PyTorch checkpoint (saved on a big endian machine)")
    begin = f.tell()
    try:
        end = [pos for _, _, pos in pickletools.genops(f)][-1] + 1  # genops: positions in f, STOP last
    except (ValueError, IndexError) as e:
        raise UnreadableFile("not a readable PyTorch checkpoint (%s)" % _reason(e))
    f.seek(begin)
    obj_pickle = f.read(end - begin)
    found = collections.OrderedDict()

    def learn(stype, key, numel):
        if numel * _itemsize(stype) > file_size:
            raise UnreadableFile("not a readable PyTorch checkpoint (storage %s of %d elements, more than the "
                                 "file holds)" % (key, numel))
        found.setdefault(key, (stype, numel))
        return _Pending()

    _torch_unpickle(obj_pickle, learn)
    f.seek(begin + len(obj_pickle))
    keys = RestrictedUnpickler(f, plain).load()
    if not isinstance(keys, list) or sorted(map(str, keys)) != sorted(found):
        raise UnreadableFile("not a readable PyTorch checkpoint (the storage list %.80r does not match the "
                             "object's storages)" % (keys,))
    storages = {}
    for key in keys:
        stype, numel = found[str(key)]
        count = f.read(8)
        if len(count) != 8 or struct.unpack("<q", count)[0] != numel:
            raise UnreadableFile("not a readable PyTorch checkpoint (storage %s: a wrong element count)" % key)
        raw = f.read(numel * _itemsize(stype))
        if len(raw) != numel * _itemsize(stype):
            raise UnreadableFile("not a readable PyTorch checkpoint (storage %s is cut short)" % key)
        storages[str(key)] = _flat_tensor(stype, raw)
    return _torch_unpickle(obj_pickle, lambda stype, key, numel: storages[key])


def load_torch(path, trust=False, weights_only=None):
    """A PyTorch checkpoint, restricted to tensors and plain data unless trust. Without trust torch.load is
    never called (torch < 2.6 hands a TorchScript archive to torch.jit.load even with weights_only=True,
    CVE-2025-32434): this module's restricted unpickler reads the archive. `weights_only` is accepted
    for compatibility and ignored."""
    import torch
    if trust:
        kwargs = {"weights_only": False} if _weights_only_supported(torch) else {}
        try:
            return torch.load(path, map_location="cpu", **kwargs)
        except FileNotFoundError:
            raise UnreadableFile("no such file")
        except Exception as e:  # noqa: BLE001
            raise UnreadableFile("not a readable PyTorch checkpoint (%s)" % _reason(e))
    try:
        with open(path, "rb") as f:
            if f.read(4) == b"PK\x03\x04" or zipfile.is_zipfile(f):
                f.seek(0)
                try:
                    zf = zipfile.ZipFile(f)
                except zipfile.BadZipFile as e:
                    raise UnreadableFile("not a readable PyTorch checkpoint (a damaged zip archive: %s)" % e)
                with zf:
                    prefix, pkl = _zip_layout(zf)
                    _check_zip_structure(f, zf)
                    refused = scan_globals(io.BytesIO(zf.read(pkl)), torch_global_allowed)
                    if refused:
                        raise RefusedGlobal(refused)
                    data = _torch_zip_load(zf, prefix, pkl)
            else:
                f.seek(0)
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
                f.seek(0)
                if f.read(1) != b"\x80":  # the tar form of PyTorch < 0.4
                    raise UnreadableFile("a tar checkpoint of PyTorch < 0.4, which is read only unrestricted; "
                                         + TRUST_HINT)
                data = _torch_legacy_load(f)
        check_plain(data, allow_tensors=True)
        return data
    except LoadError:
        raise
    except FileNotFoundError:
        raise UnreadableFile("no such file")
    except Exception as e:  # noqa: BLE001 - zip, pickle and PyTorch errors of a damaged file
        raise UnreadableFile("not a readable PyTorch checkpoint (%s)" % _reason(e))
