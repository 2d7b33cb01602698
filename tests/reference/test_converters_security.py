#!/usr/bin/python3
"""The Python converters run no code from the files they read (scripts/safe_pickle.py).

Builds malicious files in a temporary folder: templates.pkl files and PyTorch checkpoints (torch.save of
an object whose __reduce__ calls os.system / subprocess.call / exec / eval / open, hand-made zip archives
whose data.pkl names os.system) whose payload would create a marker file, and checks that each converter
(scripts/convert_vocaset_templates.py, convert_codetalker.py, convert_wav2vec2.py,
convert_speechbrain_fastspeech2.py) refuses them: exit 1, one `error: FILE: refuses to unpickle GLOBAL`
line, no marker, no output. Also: valid files still convert, --trust runs the (harmless) payload, an
integer masks pickle is not vertices, a flipped byte in data.pkl is one clear error, and safe_pickle's
restricted checkpoint reader (used when torch.load has no weights_only) gives what torch.load gives.

    /usr/bin/python3 tests/reference/test_converters_security.py [-v]
Exit code 0 when every check passes, 1 otherwise, 77 when numpy or torch cannot be imported (ctest skip;
1 when PHONEMENET_REQUIRE_DEPENDENCIES=1).
"""
import collections
import os
import pickle
import pickletools
import shlex
import struct
import subprocess
import sys
import tempfile
import unittest
import zipfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.environ.get("PHONEMENET_SOURCE_DIR") or os.path.dirname(os.path.dirname(HERE))
SCRIPTS = os.path.join(ROOT, "scripts")
PYTHON = os.environ.get("PHONEMENET_PYTHON") or sys.executable

try:
    import numpy as np
    import torch
except ImportError as e:
    # .ci/run sets PHONEMENET_REQUIRE_DEPENDENCIES=1: scripts/setup.sh installs both, so a skip is a failure.
    required = os.environ.get("PHONEMENET_REQUIRE_DEPENDENCIES") == "1"
    print("test_converters_security: %s: %s" % ("failed (PHONEMENET_REQUIRE_DEPENDENCIES=1)" if required
                                                 else "skipped", e))
    sys.exit(1 if required else 77)

sys.path.insert(0, SCRIPTS)
import safe_pickle  # noqa: E402
from convert_speechbrain_fastspeech2 import encode_safetensors  # noqa: E402
from convert_wav2vec2 import read_safetensors  # noqa: E402

TMP = tempfile.TemporaryDirectory(prefix="pn_conv_sec_")
ENV = dict(os.environ, OMP_NUM_THREADS="1")


def tmp(name):
    return os.path.join(TMP.name, name)


def run(script, *args):
    p = subprocess.run([PYTHON, os.path.join(SCRIPTS, script)] + [str(a) for a in args], env=ENV,
                       stdout=subprocess.PIPE, stderr=subprocess.PIPE, universal_newlines=True, timeout=300)
    return p.returncode, p.stdout, p.stderr


class Payload:
    """Pickles as a call of fn(*args): what a malicious file does."""

    def __init__(self, fn, *args):
        self.fn, self.args = fn, args

    def __reduce__(self):
        return self.fn, self.args


def payloads(marker):
    """(refused global, payload) for each way a pickle can run code; each creates `marker`."""
    code = "open(%r, 'w').close()" % marker
    return [("posix.system" if os.name == "posix" else "nt.system", Payload(os.system, "touch " + shlex.quote(marker))),
            ("subprocess.call", Payload(subprocess.call, ["touch", marker])),
            ("builtins.exec", Payload(exec, code)),
            ("builtins.eval", Payload(eval, code)),
            ("io.open", Payload(open, marker, "w"))]


def close_files(loaded):
    """Closes what the io.open payload returned when a test ran it on purpose."""
    for value in loaded.values():
        if hasattr(value, "close"):
            value.close()


def handmade_pkl(marker, protocol=2):
    """data.pkl bytes calling os.system('touch MARKER') written opcode by opcode (GLOBAL 'os system', or
    protocol 4's STACK_GLOBAL)."""
    cmd = ("touch " + shlex.quote(marker)).encode()
    arg = b"X" + struct.pack("<I", len(cmd)) + cmd + b"\x85"
    if protocol >= 4:
        return b"\x80\x04\x8c\x02os\x94\x8c\x06system\x94\x93\x94" + arg + b"R."
    return b"\x80\x02cos\nsystem\n" + arg + b"R."


def write_zip(path, members, prefix="archive"):
    with zipfile.ZipFile(path, "w", zipfile.ZIP_STORED) as z:
        for name, data in members.items():
            z.writestr(prefix + "/" + name, data)


def zip_members(path):
    with zipfile.ZipFile(path) as z:
        names = z.namelist()
        return names[0].split("/")[0], collections.OrderedDict(
            (n.split("/", 1)[1], z.read(n)) for n in names)


def error_line(test, stderr, path, *wants):
    """stderr is one `error: PATH: ...` line holding every want, no traceback."""
    lines = [line for line in stderr.splitlines() if line.strip()]
    test.assertEqual(len(lines), 1, stderr)
    test.assertTrue(lines[0].startswith("error: %s: " % path), stderr)
    for want in wants:
        test.assertIn(want, lines[0])
    test.assertNotIn("Traceback", stderr)
    test.assertNotIn("INTERNAL ASSERT", stderr)


# ---------------------------------------------------------------------------------------------------
# Valid fixtures


def codetalker_checkpoint():
    """codetalker_twin.py's stage-1 state dict (CodeTalker's names)."""
    path = tmp("ct_twin.pth.tar")
    if not os.path.exists(path):
        with open(tmp("ct_in.safetensors"), "wb") as f:
            f.write(encode_safetensors({"deltas": torch.randn(1, 8, 30) * 0.1}, {}))
        subprocess.run([PYTHON, os.path.join(HERE, "codetalker_twin.py"), "make-ckpt", "--compat", "--vertices", "10",
                        "--hidden", "32", "--layers", "1", "--heads", "4", "--mlp", "48", "--fqn", "4", "--n-embed",
                        "16", "--out", path, "--inputs", tmp("ct_in.safetensors"), "--expected",
                        tmp("ct_ref.safetensors")], env=ENV, check=True, stdout=subprocess.DEVNULL)
    return torch.load(path, map_location="cpu")["state_dict"]  # our own file


def fastspeech2_checkpoint():
    path = tmp("fs2_twin.ckpt")
    if not os.path.exists(path):
        subprocess.run([PYTHON, os.path.join(HERE, "fastspeech2_twin.py"), "make-ckpt", "--out", path, "--expected",
                        tmp("fs2_expected.safetensors")], env=ENV, check=True, stdout=subprocess.DEVNULL)
    return torch.load(path, map_location="cpu")


def wav2vec2_checkpoint():
    """The checked-in small wav2vec2 parity weights, as a Hugging Face state dict."""
    st = read_safetensors(os.path.join(ROOT, "tests", "data", "wav2vec2", "small_parity.safetensors"))
    return collections.OrderedDict((k[len("model."):], v) for k, v in st.items() if k.startswith("model."))


# converter script, extra arguments, state dict maker
TORCH_CONVERTERS = collections.OrderedDict([
    ("convert_codetalker.py", (["--heads", "4"], codetalker_checkpoint)),
    ("convert_wav2vec2.py", ([], wav2vec2_checkpoint)),
    ("convert_speechbrain_fastspeech2.py", ([], fastspeech2_checkpoint)),
])
STATE_DICTS = {}


def state_dict(script):
    if script not in STATE_DICTS:
        STATE_DICTS[script] = TORCH_CONVERTERS[script][1]()
    return STATE_DICTS[script]


def training_checkpoint(sd, **extra):
    """A checkpoint as training scripts save it: the weights plus epoch and optimizer state (floats)."""
    return dict({"state_dict": sd, "epoch": 3,
                 "optimizer": {"state": {}, "param_groups": [{"lr": 1e-4, "betas": (0.9, 0.999), "params": [0]}]}},
                **extra)


# ---------------------------------------------------------------------------------------------------


class TemplatesPickle(unittest.TestCase):
    """scripts/convert_vocaset_templates.py"""

    def convert(self, pkl, out, *args):
        return run("convert_vocaset_templates.py", pkl, "--out", out, *args)

    def test_payloads_are_refused_and_never_run(self):
        for protocol in (2, 4):
            marker = tmp("tpl_marker_%d" % protocol)
            for name, payload in payloads(marker):
                with self.subTest(protocol=protocol, payload=name):
                    pkl, out = tmp("evil_%d_%s.pkl" % (protocol, name)), tmp("evil_out_%d_%s" % (protocol, name))
                    with open(pkl, "wb") as f:
                        pickle.dump({"FaceTalk_1": np.zeros((4, 3)), "FaceTalk_2": payload}, f, protocol=protocol)
                    rc, stdout, stderr = self.convert(pkl, out)
                    self.assertEqual(rc, 1, stderr)
                    error_line(self, stderr, pkl, "refuses to unpickle %s (code could run)" % name, "--trust")
                    self.assertEqual(stdout, "")
                    self.assertFalse(os.path.exists(marker), name)
                    self.assertFalse(os.path.exists(out))
                    # The file is live: an unrestricted load runs it.
                    close_files(safe_pickle.load_pickle(pkl, trust=True))
                    self.assertTrue(os.path.exists(marker), name)
                    os.remove(marker)

    def test_object_arrays_and_other_codecs_are_refused(self):
        marker = tmp("tpl_obj_marker")
        cases = [("objects.pkl", pickle.dumps({"S": np.array([payloads(marker)[0][1]], dtype=object)}, protocol=2),
                  "refuses to unpickle numpy.dtype of Python objects"),
                 ("rot13.pkl", b"\x80\x02}X\x01\x00\x00\x00Sc_codecs\nencode\nX\x03\x00\x00\x00abcX\x05\x00\x00\x00"
                               b"rot13\x86Rs.", "refuses to unpickle _codecs.encode with encoding 'rot13'")]
        for name, data, want in cases:
            with self.subTest(name):
                with open(tmp(name), "wb") as f:
                    f.write(data)
                rc, _, stderr = self.convert(tmp(name), tmp(name + ".out"))
                self.assertEqual(rc, 1, stderr)
                error_line(self, stderr, tmp(name), want)
                self.assertFalse(os.path.exists(marker))
                self.assertFalse(os.path.exists(tmp(name + ".out")))

    def test_trust_loads_a_file_that_runs_code(self):
        marker = tmp("tpl_trust_marker")
        pkl = tmp("trusted.pkl")
        expr = "(open(%r, 'w').close(), __import__('numpy').ones((4, 3)))[1]" % marker
        with open(pkl, "wb") as f:
            pickle.dump({"S1": Payload(eval, expr), "S2": np.zeros((4, 3))}, f, protocol=2)
        rc, _, stderr = self.convert(pkl, tmp("trusted_out"))
        self.assertEqual(rc, 1)
        error_line(self, stderr, pkl, "refuses to unpickle builtins.eval")
        self.assertFalse(os.path.exists(marker))
        rc, stdout, stderr = self.convert(pkl, tmp("trusted_out"), "--trust")
        self.assertEqual(rc, 0, stderr)
        self.assertTrue(os.path.exists(marker))
        self.assertTrue(np.array_equal(np.load(tmp("trusted_out/S1.npy")), np.ones((4, 3), np.float32)))
        self.assertIn('"subjects": ["S1", "S2"]', stdout)

    def test_valid_templates_convert(self):
        vertices = {s: np.random.RandomState(i).rand(7, 3) for i, s in enumerate(("FaceTalk_A", "FaceTalk_B"))}
        args = []
        for s, v in vertices.items():
            np.save(tmp(s + ".npy"), v)
            args.append("%s=%s" % (s, tmp(s + ".npy")))
        py2 = tmp("py2_templates.pkl")
        subprocess.run([PYTHON, os.path.join(HERE, "make_templates_pkl.py"), py2] + args, check=True, env=ENV)
        # Python 3's protocol 2 (bytes through _codecs.encode) and numpy 2's module names.
        py3 = tmp("py3_templates.pkl")
        data = pickle.dumps(vertices, protocol=2)
        with open(py3, "wb") as f:
            f.write(data)
        np2 = tmp("np2_templates.pkl")
        self.assertIn(b"cnumpy.core.multiarray\n", data)
        with open(np2, "wb") as f:
            f.write(data.replace(b"cnumpy.core.multiarray\n", b"cnumpy._core.multiarray\n"))
        for pkl in (py2, py3, np2):
            with self.subTest(os.path.basename(pkl)):
                out = pkl + ".out"
                rc, stdout, stderr = self.convert(pkl, out)
                self.assertEqual(rc, 0, stderr)
                self.assertIn('"vertices": 7', stdout)
                for s, v in vertices.items():
                    got = np.load(os.path.join(out, s + ".npy"))
                    self.assertEqual(got.dtype, np.float32)
                    self.assertTrue(np.allclose(got, v))

    def test_integer_masks_are_not_vertices(self):
        # FLAME_masks.pkl: region -> vertex indices (int64, here 30 of them, a multiple of 3).
        pkl = tmp("FLAME_masks.pkl")
        with open(pkl, "wb") as f:
            pickle.dump({"lips": np.arange(30, dtype=np.int64), "eye_region": np.arange(30, 60)}, f, protocol=2)
        rc, stdout, stderr = self.convert(pkl, tmp("masks_out"))
        self.assertEqual(rc, 1, stderr)
        error_line(self, stderr, pkl, "subject 'lips'", "int64", "shape [30]", "floating-point")
        self.assertEqual(stdout, "")
        self.assertFalse(os.path.exists(tmp("masks_out")))
        # Python lists of integers likewise; lists of floats are vertices.
        with open(pkl, "wb") as f:
            pickle.dump({"S": [[0, 1, 2]]}, f, protocol=2)
        rc, _, stderr = self.convert(pkl, tmp("masks_out"))
        self.assertEqual(rc, 1)
        error_line(self, stderr, pkl, "subject 'S'", "int64", "shape [1, 3]")
        with open(pkl, "wb") as f:
            pickle.dump({"S": [[0.0, 1.0, 2.5]]}, f, protocol=2)
        rc, _, stderr = self.convert(pkl, tmp("masks_out"))
        self.assertEqual(rc, 0, stderr)

    def test_help_names_trust_with_a_warning(self):
        rc, stdout, _ = run("convert_vocaset_templates.py", "--help")
        self.assertEqual(rc, 0)
        self.assertIn("--trust", stdout)
        self.assertIn("WARNING", stdout)


class TorchConverters(unittest.TestCase):
    """convert_codetalker.py, convert_wav2vec2.py, convert_speechbrain_fastspeech2.py on .pth files."""

    def convert(self, script, path, out, *args):
        return run(script, path, out, *(TORCH_CONVERTERS[script][0] + list(args)))

    def assert_refused(self, script, path, out, marker, name):
        rc, stdout, stderr = self.convert(script, path, out)
        self.assertEqual(rc, 1, stderr)
        error_line(self, stderr, path, "refuses to unpickle %s (code could run); pass --trust only for files you "
                   "trust" % name)
        self.assertEqual(stdout, "")
        self.assertFalse(os.path.exists(marker))
        self.assertFalse(os.path.exists(out))
        self.assertFalse(os.path.exists(out + ".tmp"))

    def test_torch_save_payload_is_refused_then_trust_runs_it(self):
        for i, script in enumerate(TORCH_CONVERTERS):
            with self.subTest(script):
                marker = tmp("pth_marker_%d" % i)
                path, out = tmp("evil_%d.pth" % i), tmp("evil_%d.safetensors" % i)
                name, payload = payloads(marker)[0]
                torch.save(training_checkpoint(state_dict(script), hook=payload), path)
                self.assert_refused(script, path, out, marker, name)
                rc, stdout, stderr = self.convert(script, path, out, "--trust")
                self.assertEqual(rc, 0, stderr)
                self.assertTrue(os.path.exists(marker))  # it ran: --trust is the unrestricted load
                self.assertTrue(os.path.exists(out))
                self.assertIn('"tensors": ', stdout)

    def test_handmade_zip_naming_os_system_is_refused(self):
        for i, script in enumerate(TORCH_CONVERTERS):
            for protocol in (2, 4):
                with self.subTest(script, protocol=protocol):
                    marker = tmp("zip_marker_%d_%d" % (i, protocol))
                    path, out = tmp("handmade_%d_%d.pth" % (i, protocol)), tmp("handmade_%d_%d.st" % (i, protocol))
                    write_zip(path, {"data.pkl": handmade_pkl(marker, protocol), "version": "3\n"})
                    self.assert_refused(script, path, out, marker, "os.system")
        # The file is live: torch.load without weights_only runs it.
        try:
            torch.load(tmp("handmade_0_2.pth"), map_location="cpu")
        except Exception:  # noqa: BLE001 - os.system's return value is no checkpoint
            pass
        self.assertTrue(os.path.exists(tmp("zip_marker_0_2")))

    def test_valid_checkpoints_still_convert(self):
        for i, script in enumerate(TORCH_CONVERTERS):
            for layout in ("state dict", "training checkpoint"):
                with self.subTest(script, layout=layout):
                    sd = state_dict(script)
                    path, out = tmp("valid_%d_%s.pth" % (i, layout[0])), tmp("valid_%d_%s.st" % (i, layout[0]))
                    torch.save(sd if layout == "state dict" else training_checkpoint(sd), path)
                    rc, stdout, stderr = self.convert(script, path, out)
                    self.assertEqual(rc, 0, stderr)
                    self.assertIn('"tensors": ', stdout)
                    self.assertGreater(len(read_safetensors(out)), 10)

    def test_flipped_byte_in_data_pkl_is_one_clear_error(self):
        for i, script in enumerate(TORCH_CONVERTERS):
            path = tmp("flip_src_%d.pth" % i)
            torch.save(state_dict(script), path)
            prefix, members = zip_members(path)
            pkl = members["data.pkl"]
            with open(path, "rb") as f:
                raw = f.read()
            # 1. A byte of data.pkl flipped in place (its CRC no longer matches).
            flipped = bytearray(raw)
            flipped[raw.index(pkl) + len(pkl) // 2] ^= 0xFF
            with open(tmp("flip_crc_%d.pth" % i), "wb") as f:
                f.write(flipped)
            # 2. The first persistent-id opcode of data.pkl flipped, the archive rewritten (CRC matches).
            pos = next(p for op, _, p in pickletools.genops(pkl) if op.name == "BINPERSID")
            damaged = bytearray(pkl)
            damaged[pos] ^= 0xFF
            write_zip(tmp("flip_op_%d.pth" % i), dict(members, **{"data.pkl": bytes(damaged)}), prefix)
            for case in ("crc", "op"):
                with self.subTest(script, case=case):
                    bad, out = tmp("flip_%s_%d.pth" % (case, i)), tmp("flip_%s_%d.st" % (case, i))
                    rc, stdout, stderr = self.convert(script, bad, out)
                    self.assertEqual(rc, 1, stderr)
                    error_line(self, stderr, bad, "not a readable PyTorch checkpoint (")
                    self.assertEqual(stdout, "")
                    self.assertFalse(os.path.exists(out))

    def test_help_names_trust_with_a_warning(self):
        for script in TORCH_CONVERTERS:
            with self.subTest(script):
                rc, stdout, _ = run(script, "--help")
                self.assertEqual(rc, 0)
                self.assertIn("--trust", stdout)
                self.assertIn("WARNING", stdout)


class SafePickleCheckpoints(unittest.TestCase):
    """safe_pickle.load_torch in this process: torch's weights_only path (None) and the restricted
    unpickler that replaces it where torch.load has no weights_only (False)."""

    PATHS = (None, False)

    def test_every_payload_is_refused_on_both_paths_and_formats(self):
        marker = tmp("inproc_marker")
        for name, payload in payloads(marker):
            for zip_format in (True, False):
                path = tmp("inproc_%s_%s.pth" % (name, zip_format))
                torch.save({"state_dict": {"w": torch.ones(2)}, "x": payload}, path,
                           _use_new_zipfile_serialization=zip_format)
                for weights_only in self.PATHS:
                    with self.subTest(name, zip=zip_format, weights_only=weights_only):
                        with self.assertRaises(safe_pickle.RefusedGlobal) as cm:
                            safe_pickle.load_torch(path, weights_only=weights_only)
                        self.assertEqual(cm.exception.name, name)
                        self.assertFalse(os.path.exists(marker))
                with self.subTest(name, zip=zip_format, trust=True):
                    close_files(safe_pickle.load_torch(path, trust=True))
                    self.assertTrue(os.path.exists(marker))
                    os.remove(marker)
        for protocol in (2, 4):
            path = tmp("inproc_handmade_%d.pth" % protocol)
            write_zip(path, {"data.pkl": handmade_pkl(marker, protocol), "version": "3\n"})
            for weights_only in self.PATHS:
                with self.subTest("handmade", protocol=protocol, weights_only=weights_only):
                    with self.assertRaises(safe_pickle.RefusedGlobal) as cm:
                        safe_pickle.load_torch(path, weights_only=weights_only)
                    self.assertEqual(cm.exception.name, "os.system")
                    self.assertFalse(os.path.exists(marker))

    def test_restricted_reader_gives_what_torch_load_gives(self):
        g = torch.Generator().manual_seed(3)
        base = torch.randn(4, 5, generator=g)
        sd = collections.OrderedDict([
            ("f32", base), ("view", base[:, 1]), ("t", base.t()), ("offset", base.view(-1)[7:12]),
            ("f64", torch.randn(3, generator=g).double()), ("f16", torch.randn(3, generator=g).half()),
            ("bf16", torch.randn(3, generator=g).bfloat16()), ("i64", torch.arange(6).view(2, 3)),
            ("i32", torch.arange(3, dtype=torch.int32)), ("u8", torch.arange(3, dtype=torch.uint8)),
            ("bool", torch.tensor([True, False, True])), ("scalar", torch.tensor(2.5)),
            ("empty", torch.zeros(0, 3)), ("param", torch.nn.Parameter(torch.ones(2)))])
        sd._metadata = {"": {"version": 1}}
        path = tmp("inproc_valid.pth")
        torch.save(training_checkpoint(sd, name="run", flag=True, nothing=None, ids={1, 2}), path)
        want = torch.load(path, map_location="cpu")
        for weights_only in self.PATHS:
            with self.subTest(weights_only=weights_only):
                got = safe_pickle.load_torch(path, weights_only=weights_only)
                self.assertEqual(set(got), set(want))
                self.assertEqual(got["optimizer"], want["optimizer"])
                self.assertEqual(got["ids"], {1, 2})
                self.assertEqual(list(got["state_dict"]), list(sd))
                for k, t in sd.items():
                    self.assertEqual(got["state_dict"][k].dtype, t.dtype, k)
                    self.assertTrue(torch.equal(got["state_dict"][k], t.detach()), k)

    def test_torchscript_archives_and_non_checkpoints_are_refused(self):
        ts = tmp("scripted.pt")
        torch.jit.script(torch.nn.Linear(2, 2)).save(ts)
        plain = tmp("plain.pkl")
        with open(plain, "wb") as f:
            pickle.dump({"w": 1}, f)
        np.save(tmp("array.npy"), np.zeros(3))
        for path, want in ((ts, "a TorchScript archive"), (plain, "neither a zip archive nor"),
                           (tmp("array.npy"), "neither a zip archive nor"), (tmp("missing.pth"), "no such file")):
            for weights_only in self.PATHS:
                with self.subTest(os.path.basename(path), weights_only=weights_only):
                    with self.assertRaises(safe_pickle.UnreadableFile) as cm:
                        safe_pickle.load_torch(path, weights_only=weights_only)
                    self.assertIn(want, str(cm.exception))

    def test_every_flipped_byte_of_data_pkl_is_a_load_error_or_loads(self):
        path = tmp("inproc_flip_src.pth")
        torch.save(training_checkpoint(collections.OrderedDict(a=torch.randn(3, 4), b=torch.arange(5))), path)
        prefix, members = zip_members(path)
        pkl = members["data.pkl"]
        outcomes = collections.Counter()
        for i in range(len(pkl)):
            for mask in (0xFF, 0x01):
                damaged = bytearray(pkl)
                damaged[i] ^= mask
                write_zip(tmp("inproc_flip.pth"), dict(members, **{"data.pkl": bytes(damaged)}), prefix)
                for weights_only in self.PATHS:
                    try:
                        safe_pickle.load_torch(tmp("inproc_flip.pth"), weights_only=weights_only)
                        outcomes["loaded"] += 1
                    except safe_pickle.LoadError as e:
                        self.assertNotIn("\n", str(e))
                        self.assertNotIn("INTERNAL ASSERT", str(e))
                        outcomes[type(e).__name__] += 1
        self.assertGreater(outcomes["UnreadableFile"], len(pkl))

    def test_messages_of_damaged_files_are_one_line_without_pytorch_bug_reports(self):
        e = RuntimeError('isTensor() INTERNAL ASSERT FAILED at "../aten/src/ATen/core/ivalue_inl.h":133, please '
                         "report a bug to PyTorch. Expected Tensor but got Int\nmore")
        self.assertEqual(safe_pickle._reason(e), "RuntimeError: PyTorch's reader found inconsistent data")
        self.assertEqual(safe_pickle._reason(ValueError("a\nb")), "ValueError: a")


# ---------------------------------------------------------------------------------------------------
# Zip archives that another reader (PyTorch's miniz) reads differently, and TorchScript


TORCHSCRIPT_MAKER = r"""
import sys
import torch


class Scripted(torch.nn.Module):
    def __init__(self):
        super().__init__()
        self.x = 1

    def forward(self, a: int) -> int:
        return a

    @torch.jit.export
    def __getstate__(self):
        return (self.x, self.training)

    @torch.jit.export
    def __setstate__(self, state: tuple[int, bool]):
        t = torch.from_file(%r, True, 4, dtype=torch.uint8)  # creates the marker file
        self.x = state[0] + int(t.sum())
        self.training = state[1]


torch.jit.save(torch.jit.script(Scripted()), sys.argv[1])
"""


def torchscript_file(path, marker):
    """A TorchScript archive whose __setstate__ (run by torch.jit.load) creates `marker`."""
    maker = path + ".maker.py"
    with open(maker, "w") as f:
        f.write(TORCHSCRIPT_MAKER % marker)
    subprocess.run([PYTHON, maker, path], env=ENV, check=True)


def zip_local(name, data):
    import zlib
    return struct.pack("<IHHHHHIIIHH", 0x04034b50, 20, 0, 0, 0, 0, zlib.crc32(data), len(data), len(data),
                       len(name), 0) + name + data


def zip_central(name, data, offset, comment=b""):
    import zlib
    return struct.pack("<IHHHHHHIIIHHHHHII", 0x02014b50, 20, 20, 0, 0, 0, 0, zlib.crc32(data), len(data),
                       len(data), len(name), 0, len(comment), 0, 0, 0, offset) + name + comment


def zip_polyglot(path, for_zipfile, for_offsets):
    """A zip whose end record points (by its offset) at the central directory of `for_offsets` (what a
    reader that trusts offsets, such as miniz, sees) while Python's zipfile, which corrects offsets by
    where the central directory actually ends, sees `for_zipfile`. Both are lists of (name, data)."""
    b_local, b_offsets = b"", []
    for name, data in for_offsets:
        b_offsets.append(len(b_local))
        b_local += zip_local(name, data)
    a_local = b"".join(zip_local(n, d) for n, d in for_zipfile)
    size_a = sum(len(zip_central(n, d, 0)) for n, d in for_zipfile)
    size_b = sum(len(zip_central(n, d, 0)) for n, d in for_offsets)
    size = max(size_a, size_b)  # both directories padded (the last comment) to one size

    def directory(entries, offsets, pad):
        return b"".join(zip_central(n, d, o, b" " * pad if i == len(entries) - 1 else b"")
                        for i, ((n, d), o) in enumerate(zip(entries, offsets)))

    b_local += b"\0" * max(0, len(a_local) - len(b_local))  # keeps A's recorded offsets >= 0
    b_dir_at = len(b_local)
    a_at = b_dir_at + size
    concat = a_at + len(a_local) - b_dir_at  # what zipfile adds to every offset
    a_offsets, pos = [], a_at
    for name, data in for_zipfile:
        a_offsets.append(pos - concat)
        pos += len(zip_local(name, data))
    out = (b_local + directory(for_offsets, b_offsets, size - size_b) + a_local
           + directory(for_zipfile, a_offsets, size - size_a)
           + struct.pack("<IHHHHIIH", 0x06054b50, 0, 0, len(for_offsets), len(for_offsets), size, b_dir_at, 0))
    with open(path, "wb") as f:
        f.write(out)


def zip_entries(path):
    with zipfile.ZipFile(path) as z:
        return [(i.filename.encode(), z.read(i)) for i in z.infolist()]


class ZipReadersAgree(unittest.TestCase):
    """A checkpoint is read only when every zip reader would see the same entries, and never holds
    TorchScript (torch.load on torch < 2.6 hands TorchScript to torch.jit.load, which runs its code,
    even with weights_only=True: CVE-2025-32434)."""

    @classmethod
    def setUpClass(cls):
        cls.marker = tmp("ts_marker")
        cls.ts = tmp("scripted_evil.pt")
        torchscript_file(cls.ts, cls.marker)
        cls.benign = tmp("benign.pt")
        torch.save({"w": torch.ones(3)}, cls.benign)

    def setUp(self):
        if os.path.exists(self.marker):
            os.remove(self.marker)

    def assert_refused(self, path, *wants):
        for i, script in enumerate(TORCH_CONVERTERS):
            with self.subTest(script, file=os.path.basename(path)):
                out = tmp("zr_%s_%d.st" % (os.path.basename(path), i))
                rc, stdout, stderr = run(script, path, out, *TORCH_CONVERTERS[script][0])
                self.assertEqual(rc, 1, stderr)
                error_line(self, stderr, path, *wants)
                self.assertEqual(stdout, "")
                self.assertFalse(os.path.exists(self.marker), "the file's TorchScript ran")
                self.assertFalse(os.path.exists(out))
        for weights_only in (None, False):
            with self.assertRaises(safe_pickle.UnreadableFile):
                safe_pickle.load_torch(path, weights_only=weights_only)
            self.assertFalse(os.path.exists(self.marker))

    def test_the_torchscript_file_is_live(self):
        torch.jit.load(self.ts)
        self.assertTrue(os.path.exists(self.marker))

    def test_torchscript_is_refused(self):
        self.assert_refused(self.ts, "a TorchScript archive (it holds code)", "--trust")

    def test_polyglot_zipfile_sees_a_checkpoint_torch_sees_torchscript(self):
        path = tmp("polyglot.pt")
        zip_polyglot(path, zip_entries(self.benign), zip_entries(self.ts))
        with zipfile.ZipFile(path) as z:  # Python's zipfile sees the harmless checkpoint
            self.assertTrue(all(n.startswith("benign/") for n in z.namelist()), z.namelist())
        self.assert_refused(path, "not a readable PyTorch checkpoint (the central directory is",
                            "could be read differently by another reader")
        torch.jit.load(path)  # PyTorch's reader sees the TorchScript, and runs it
        self.assertTrue(os.path.exists(self.marker))

    def test_data_before_or_between_entries_is_refused(self):
        with open(self.benign, "rb") as f:
            raw = f.read()
        prepended = tmp("prepended.pt")
        with open(prepended, "wb") as f:
            f.write(b"\0" * 64 + raw)
        with zipfile.ZipFile(prepended) as z:  # zipfile corrects the offsets and reads it
            self.assertEqual(len(z.read("benign/data.pkl")) > 0, True)
        self.assert_refused(prepended, "could be read differently")
        # An entry hidden between two listed ones (the central directory skips it).
        entries = zip_entries(self.benign)
        hidden = zip_local(b"benign/code/__torch__.py", b"def f(): pass\n")
        blob, offsets = b"", []
        for i, (name, data) in enumerate(entries):
            offsets.append(len(blob))
            blob += zip_local(name, data) + (hidden if i == 0 else b"")
        directory = b"".join(zip_central(n, d, o) for (n, d), o in zip(entries, offsets))
        gap = tmp("gap.pt")
        with open(gap, "wb") as f:
            f.write(blob + directory + struct.pack("<IHHHHIIH", 0x06054b50, 0, 0, len(entries), len(entries),
                                                   len(directory), len(blob), 0))
        self.assertEqual(safe_pickle.load_torch(tmp("benign.pt"))["w"].tolist(), [1.0, 1.0, 1.0])
        self.assert_refused(gap, "unlisted bytes before entry")

    def test_torchscript_parts_in_a_checkpoint_are_refused(self):
        prefix, members = zip_members(self.benign)
        for part in ("code/__torch__.py", "constants.pkl", "data.debug_pkl"):
            path = tmp("part_%s.pt" % part.replace("/", "_"))
            write_zip(path, dict(members, **{part: b"x"}), prefix)
            self.assert_refused(path, "a TorchScript archive (it holds code)")

    def test_torch_load_is_never_called_without_trust(self):
        sd = collections.OrderedDict(a=torch.randn(3, 2), b=torch.arange(4), c=torch.randn(2).bfloat16())
        paths = []
        for zip_format in (True, False):
            paths.append(tmp("no_torch_load_%s.pth" % zip_format))
            torch.save(training_checkpoint(sd), paths[-1], _use_new_zipfile_serialization=zip_format)
        real = torch.load

        def forbidden(*args, **kwargs):
            raise AssertionError("torch.load called without --trust")

        torch.load = forbidden
        try:
            for path in paths:
                with self.subTest(os.path.basename(path)):
                    got = safe_pickle.load_torch(path)
                    self.assertEqual(got["epoch"], 3)
                    for k, t in sd.items():
                        self.assertEqual(got["state_dict"][k].dtype, t.dtype)
                        self.assertTrue(torch.equal(got["state_dict"][k], t))
        finally:
            torch.load = real


# ---------------------------------------------------------------------------------------------------
# Outputs (scripts/safe_output.py: the rules of phonemenet/core/output.h)


class Outputs(unittest.TestCase):
    """Where the converters write: planted links are not followed, FIFOs and devices are written into
    (never replaced), folders are refused before any work, a link the user named writes its target."""

    @classmethod
    def setUpClass(cls):
        cls.ckpt = tmp("out_w2v.pth")
        torch.save(wav2vec2_checkpoint(), cls.ckpt)
        cls.reference = tmp("out_reference.st")
        rc, _, stderr = run("convert_wav2vec2.py", cls.ckpt, cls.reference)
        assert rc == 0, stderr
        with open(cls.reference, "rb") as f:
            cls.expected = f.read()

    def setUp(self):
        self.dir = tempfile.mkdtemp(dir=TMP.name)
        self.victim = os.path.join(self.dir, "victim.txt")
        with open(self.victim, "w") as f:
            f.write("precious\n")

    def assert_victim_intact(self):
        with open(self.victim) as f:
            self.assertEqual(f.read(), "precious\n")

    def test_links_planted_at_temporary_names_are_not_followed(self):
        for i, script in enumerate(TORCH_CONVERTERS):
            with self.subTest(script):
                out = os.path.join(self.dir, "out_%d.st" % i)
                os.symlink(self.victim, out + ".tmp")  # the old temporary name
                path = tmp("out_valid_%d.pth" % i)
                torch.save(state_dict(script), path)
                rc, _, stderr = run(script, path, out, *TORCH_CONVERTERS[script][0])
                self.assertEqual(rc, 0, stderr)
                self.assert_victim_intact()
                self.assertTrue(os.path.isfile(out) and not os.path.islink(out))
                self.assertGreater(len(read_safetensors(out)), 10)
        # templates: <subject>.npy.partial was the temporary name
        pkl = os.path.join(self.dir, "templates.pkl")
        with open(pkl, "wb") as f:
            pickle.dump({"S1": np.zeros((4, 3)), "S2": np.ones((4, 3))}, f, protocol=2)
        out = os.path.join(self.dir, "templates")
        os.makedirs(out)
        os.symlink(self.victim, os.path.join(out, "S1.npy.partial"))
        rc, _, stderr = run("convert_vocaset_templates.py", pkl, "--out", out)
        self.assertEqual(rc, 0, stderr)
        self.assert_victim_intact()
        self.assertTrue(np.array_equal(np.load(os.path.join(out, "S1.npy")), np.zeros((4, 3), np.float32)))
        # a link already named S1.npy inside the folder is replaced as a name (--force), never followed
        os.remove(os.path.join(out, "S1.npy"))
        os.symlink(self.victim, os.path.join(out, "S1.npy"))
        rc, _, stderr = run("convert_vocaset_templates.py", pkl, "--out", out, "--force")
        self.assertEqual(rc, 0, stderr)
        self.assert_victim_intact()
        self.assertFalse(os.path.islink(os.path.join(out, "S1.npy")))
        self.assertEqual(sorted(os.listdir(out)), ["S1.npy", "S1.npy.partial", "S2.npy"])  # no temporaries left

    def test_a_fifo_gets_the_bytes_and_stays_a_fifo(self):
        import select
        import stat
        import threading
        fifo = os.path.join(self.dir, "out.fifo")
        os.mkfifo(fifo)
        fd = os.open(fifo, os.O_RDWR | os.O_NONBLOCK)  # a reader that never blocks the writer's open
        got, done = bytearray(), threading.Event()

        def reader():
            while True:
                ready, _, _ = select.select([fd], [], [], 0.05)
                if ready:
                    got.extend(os.read(fd, 1 << 16))
                elif done.is_set():
                    return

        thread = threading.Thread(target=reader)
        thread.start()
        try:
            rc, _, stderr = run("convert_wav2vec2.py", self.ckpt, fifo)
        finally:
            done.set()
            thread.join()
            os.close(fd)
        self.assertEqual(rc, 0, stderr)
        self.assertTrue(stat.S_ISFIFO(os.lstat(fifo).st_mode), "the FIFO was replaced")
        self.assertEqual(bytes(got), self.expected)

    def test_a_character_device_stays_a_device(self):
        import stat
        null = os.path.join(self.dir, "null")
        try:
            os.mknod(null, stat.S_IFCHR | 0o666, os.makedev(1, 3))  # a copy of /dev/null
        except (PermissionError, OSError) as e:
            self.skipTest("mknod: %s" % e)
        rc, stdout, stderr = run("convert_wav2vec2.py", self.ckpt, null)
        self.assertEqual(rc, 0, stderr)
        self.assertIn('"tensors": ', stdout)
        self.assertTrue(stat.S_ISCHR(os.lstat(null).st_mode), "the device was replaced by a regular file")
        self.assertEqual(sorted(os.listdir(self.dir)), ["null", "victim.txt"])

    def test_a_named_link_writes_its_target(self):
        target = os.path.join(self.dir, "real.st")
        link = os.path.join(self.dir, "link.st")
        os.symlink("real.st", link)
        rc, _, stderr = run("convert_wav2vec2.py", self.ckpt, link)
        self.assertEqual(rc, 0, stderr)
        self.assertTrue(os.path.islink(link), "the link was replaced")
        with open(target, "rb") as f:
            self.assertEqual(f.read(), self.expected)
        # into an existing file too
        os.symlink("victim.txt", os.path.join(self.dir, "to_victim.st"))
        rc, _, stderr = run("convert_wav2vec2.py", self.ckpt, os.path.join(self.dir, "to_victim.st"))
        self.assertEqual(rc, 0, stderr)
        with open(self.victim, "rb") as f:
            self.assertEqual(f.read(), self.expected)

    def test_folders_and_sockets_are_refused_before_any_work(self):
        import socket
        sock_path = os.path.join(self.dir, "s.sock")
        sock = socket.socket(socket.AF_UNIX)
        sock.bind(sock_path)
        try:
            for out, want in ((self.dir, "is a folder"), (sock_path, "is a socket")):
                for script in TORCH_CONVERTERS:
                    with self.subTest(script, out=want):
                        # a missing checkpoint: the output is checked first
                        rc, stdout, stderr = run(script, tmp("missing.pth"), out)
                        self.assertEqual(rc, 1, stderr)
                        error_line(self, stderr, out, want)
                        self.assertEqual(stdout, "")
        finally:
            sock.close()
        self.assertEqual(sorted(os.listdir(self.dir)), ["s.sock", "victim.txt"])
        pkl = os.path.join(self.dir, "templates.pkl")
        with open(pkl, "wb") as f:
            pickle.dump({"S1": np.zeros((4, 3))}, f, protocol=2)
        out = os.path.join(self.dir, "templates")
        os.makedirs(os.path.join(out, "S1.npy"))
        rc, _, stderr = run("convert_vocaset_templates.py", pkl, "--out", out, "--force")
        self.assertEqual(rc, 1, stderr)
        error_line(self, stderr, os.path.join(out, "S1.npy"), "is a folder")


class TemplatesSizes(unittest.TestCase):
    """A pickle declaring arrays larger than itself is one error line, before any allocation."""

    def test_declared_size_beyond_the_file_is_refused(self):
        for rows in (2 ** 27, 2 ** 40):
            with self.subTest(rows=rows):
                # {'S1': numpy.ndarray((rows, 3))}: no data, numpy would allocate rows * 24 bytes
                data = (b"\x80\x02}q\x00X\x02\x00\x00\x00S1q\x01cnumpy\nndarray\nq\x02(\x8a\x08"
                        + struct.pack("<q", rows) + b"K\x03\x86q\x03tq\x04Rq\x05s.")
                pkl = tmp("declared_%d.pkl" % rows)
                with open(pkl, "wb") as f:
                    f.write(data)
                rc, stdout, stderr = run("convert_vocaset_templates.py", pkl, "--out", tmp("declared_out"))
                self.assertEqual(rc, 1, stderr)
                error_line(self, stderr, pkl, "an array of shape [%d, 3] (%d bytes) is declared in a file of %d "
                           "bytes" % (rows, rows * 24, len(data)))
                self.assertNotIn("MemoryError", stderr)
                self.assertFalse(os.path.exists(tmp("declared_out")))

    def test_an_array_without_data_is_zeros_not_uninitialized_memory(self):
        pkl = tmp("nodata.pkl")
        with open(pkl, "wb") as f:  # numpy.ndarray((2, 2)), filled by nothing
            f.write(b"\x80\x02}q\x00X\x02\x00\x00\x00S1q\x01cnumpy\nndarray\nq\x02K\x02K\x02\x86q\x03\x85q\x04Rq\x05s.")
        self.assertTrue(np.array_equal(safe_pickle.load_pickle(pkl)["S1"], np.zeros((2, 2))))


if __name__ == "__main__":
    result = unittest.main(exit=False, verbosity=2 if "-v" in sys.argv else 1).result
    TMP.cleanup()
    sys.exit(0 if result.wasSuccessful() else 1)
