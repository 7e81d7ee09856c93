"""Native build of the unmodified firmware against the Arduino shim.

The firmware sources (``firmware/src/main.cpp``, ``firmware/lib/w2r_core/
src/*.cpp``), the tables generated from the spec being emulated, and the shim
and models in ``hil/native/*.cpp`` are compiled with the host g++ into one
shared library, cached under ``~/.cache/w2r/hil/<hash>/`` (:func:`shared_cache`:
one cache for every checkout on the machine) where the hash covers the
bytes of every input: the spec, the generator that renders it
(``codegen/``), every source and header in the include path, the flags and
the compiler: any change to one gives a new build, and an unchanged tree is
never rebuilt. The key is computed from the inputs, not from the rendered
tables, so a cache hit neither validates nor renders the spec (the caller
has usually loaded it already); the tables are rendered on a miss only.

The generated files are rendered from the spec (``w2r.codegen``) into the
cache rather than taken from ``firmware/src/generated``: ``--gait other.yaml``
must emulate a firmware built for that spec, and the checked-in copy may be
stale. Their directory comes first in the include path, so a core module's
``#include "w2r_config.h"`` finds them.

Every build links MuJoCo's C library (``libmujoco.so.*`` and its headers
from the PyPI ``mujoco`` wheel, found without importing the Python package;
rpath to the wheel's directory): the physics twin (``native/twin.cpp``) is
part of the one library, so the replay and the twin run the same firmware
objects and models, and a test of one covers the build of the other. The
replay path never calls into MuJoCo. The MuJoCo version is part of the build
key.

The shim's objects (``hil/native/*.cpp`` include nothing generated and no
firmware header) are kept under ``objects/`` in the cache, keyed by their
own inputs, so a build for another spec, and the shim self-test sketch,
compile only the firmware (or the sketch) and link (:func:`_shared_objects`).
A spec whose tables render the same as another's (it differs in the twin's
plant, a fit's notes or its file name only) compiles nothing: the library is
kept under ``libs/`` by a second key of the rendered code (:func:`_same_code`).

Variants: ``normal`` (-O2 with link-time optimisation) and ``asan``
(AddressSanitizer + UBSan; Python must run with libasan preloaded, see
:func:`sanitizer_env`).
"""

import argparse
import fcntl
import functools
import hashlib
import os
import shutil
import sys
import tempfile
from pathlib import Path

from . import cache_trim

# subprocess is imported where a compiler runs (a cache miss): a warm
# `w2r-hil run` starts no process and need not import it.


HIL_DIR = Path(__file__).resolve().parent
NATIVE_DIR = HIL_DIR / "native"
SKETCH_DIR = NATIVE_DIR / "test_sketch"
LIB_NAME = "libw2r_hil.so"

CXX = os.environ.get("CXX", "g++")
# W2R_HIL_COST: the controller's section marks call the HIL's loop() cost
# model (hil/native/hil_cost.cpp); on the robot they compile to nothing.
COMMON_FLAGS = ["-std=c++11", "-Wall", "-Wextra", "-Werror", "-fPIC", "-DW2R_HIL_COST"]
VARIANTS = {
    # -g: symbols for profilers and crash reports; same code. -flto with
    # -fno-semantic-interposition: shim calls such as micros(),
    # Serial.available() and SPI.beginTransaction() inline into the
    # firmware's board layer (callgrind: -10 % per step; the library is linked
    # -Bsymbolic, so nothing interposes them anyway). No -ffast-math or
    # -march: results stay bit-identical on every x86-64.
    "normal": ["-O2", "-g", "-flto=auto", "-fno-semantic-interposition"],
    # -fno-sanitize-recover: undefined behaviour aborts the run, so a test
    # cannot pass over a report it did not read.
    "asan": ["-O1", "-g", "-fno-omit-frame-pointer", "-fsanitize=address,undefined",
             "-fno-sanitize-recover=all"],
}


class BuildError(RuntimeError):
    """The native build failed; str() names what and includes compiler output."""


@functools.lru_cache(maxsize=None)
def mujoco_dist():
    """(include dir, libmujoco path, version) of the installed mujoco wheel.

    find_spec locates the package without importing it (the Python
    bindings, GL loaders and all are not needed to link the C library).
    """
    import importlib.util
    import re
    spec = importlib.util.find_spec("mujoco")
    if spec is None or not spec.submodule_search_locations:
        raise BuildError("the mujoco package is not installed (pip install mujoco): "
                         "the HIL links its C library")
    pkg = Path(list(spec.submodule_search_locations)[0])
    inc = pkg / "include"
    header = inc / "mujoco" / "mujoco.h"
    m = re.search(r"#define\s+mjVERSION_HEADER\s+(\d+)", header.read_text(errors="replace")) \
        if header.is_file() else None
    if not m:
        raise BuildError("%s has no include/mujoco/mujoco.h with mjVERSION_HEADER" % pkg)
    v = int(m.group(1))
    version = "%d.%d.%d" % (v // 1000000, v // 1000 % 1000, v % 1000)
    # The library of the headers' version (an upgrade in place may leave
    # another libmujoco.so.* behind).
    lib = pkg / ("libmujoco.so." + version)
    if not lib.is_file():
        raise BuildError("%s has no libmujoco.so.%s to go with its headers" % (pkg, version))
    return inc, lib, version


_preloaded = []


def load_library(path):
    """ctypes handle of a built HIL library (a private copy of it: every
    Device gets its own firmware globals).

    This environment's libmujoco is loaded first, RTLD_GLOBAL. The cache
    is shared by every checkout and keyed by content and MuJoCo version, so
    a cached library's RUNPATH may name the venv of the checkout that built
    it, deleted since; a library already loaded under the soname it NEEDs
    satisfies the dynamic linker whatever that RUNPATH says.
    """
    import ctypes
    import shutil
    import tempfile
    if not _preloaded:
        _preloaded.append(ctypes.CDLL(str(mujoco_dist()[1]), mode=os.RTLD_NOW | os.RTLD_GLOBAL))
    tmpdir = tempfile.mkdtemp(prefix="w2r-hil-")
    private = os.path.join(tmpdir, os.path.basename(str(path)))
    cache_trim.mark_used(path)
    shutil.copyfile(path, private)
    try:
        return ctypes.CDLL(private, mode=os.RTLD_NOW | os.RTLD_LOCAL)
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)


def repo_root():
    """The checkout holding firmware/ (hil/ sits at its top level)."""
    env = os.environ.get("W2R_ROOT")
    return Path(env).resolve() if env else HIL_DIR.parent


def shared_cache():
    """The per-user build cache every checkout on the machine shares
    ($W2R_CACHE, else $XDG_CACHE_HOME/w2r or ~/.cache/w2r). Entries are
    keyed by the bytes of their inputs, never by where a checkout lives, so
    a fresh clone of unchanged sources finds its builds there."""
    env = os.environ.get("W2R_CACHE")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "w2r"


def cache_root(root=None):
    env = os.environ.get("W2R_HIL_CACHE")
    return Path(env) if env else shared_cache() / "hil"


def include_dirs(root, generated):
    # The shim comes first so <Arduino.h> and <SPI.h> resolve to it; the
    # spec's generated files before the checked-in ones.
    return [NATIVE_DIR, generated, root / "firmware" / "src", root / "firmware" / "lib" / "w2r_core" / "src"]


def firmware_sources(root, generated):
    fw = root / "firmware"
    main = fw / "src" / "main.cpp"
    if not main.is_file():
        raise BuildError("%s not found: the firmware is not there to build" % main)
    return ([main] + sorted(generated.glob("*.cpp"))
            + sorted((fw / "lib" / "w2r_core" / "src").glob("*.cpp")))


def generate(spec_path, root, model=None):
    """Render the spec's firmware files into the cache; returns their directory.

    model: the spec already loaded from spec_path (skips loading it again).

    The directory is named by a hash of the rendered text, so equal specs
    share it and it never changes under a running build. model: the spec
    already loaded (else it is loaded here).
    """
    from w2r.codegen import load_spec
    from w2r.codegen.render import render_all

    from .specview import full_model
    if model is None:
        model = load_spec(str(spec_path))
    model = full_model(model)
    files, _, _ = render_all(model, os.path.basename(str(spec_path)))
    h = hashlib.sha256()
    for name in sorted(files):
        h.update(name.encode() + b"\0" + files[name].encode() + b"\0")
    out = cache_root(root) / ("gen-" + h.hexdigest()[:20]) / "generated"
    if not out.is_dir():
        out.parent.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=".tmp-gen-", dir=out.parent.parent))
        try:
            (tmp / "generated").mkdir()
            for name, text in files.items():
                (tmp / "generated" / name).write_text(text, encoding="utf-8")
            try:
                os.replace(tmp, out.parent)
            except OSError:
                if not out.is_dir():  # lost a race to an identical writer: fine
                    raise
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    return out


def default_spec(root=None):
    return (root or repo_root()) / "gait.yaml"


def shim_sources():
    return sorted(NATIVE_DIR.glob("*.cpp"))


def _headers(dirs):
    out = set()
    for d in dirs:
        if d.is_dir():
            for ext in ("*.h", "*.hpp", "*.inc"):
                out.update(d.rglob(ext))
    return sorted(out)


@functools.lru_cache(maxsize=None)
def _compiler_stamp():
    """Which compiler, cheaply: its resolved path, size and mtime (an
    upgrade changes them); no process is started on the hit path."""
    exe = shutil.which(CXX)
    if exe is None:
        raise BuildError("cannot run the C++ compiler %r: not found on PATH" % CXX)
    real = os.path.realpath(exe)
    st = os.stat(real)
    return "%s %d %d" % (real, st.st_size, st.st_mtime_ns)


def codegen_files():
    """The generator's own files: the validated model and the rendered
    tables are a function of the spec's bytes and these."""
    import w2r.codegen as cg
    d = Path(cg.__file__).resolve().parent
    return sorted(list(d.glob("*.py")) + list((d / "design").glob("*.py"))
                  + list((d / "templates").glob("*.j2")))


@functools.lru_cache(maxsize=None)
def _codegen_digest():
    h = hashlib.sha256()
    for path in codegen_files():
        h.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


def spec_bytes(spec_path) -> bytes:
    """The bytes a spec is made of: its own and those of every base spec
    its `extends:` chain names (w2r.codegen.spec_files), so that editing
    gait.yaml invalidates what was cached for a spec extending it."""
    from w2r.codegen import spec_files
    files = spec_files(str(spec_path))
    if len(files) < 2:   # a whole spec: its bytes (unreadable: the same error as before)
        return files[0][1] if files else Path(spec_path).read_bytes()
    return b"".join(b"%d\0" % len(data) + data for _, data in files)


def model_hash(spec_path):
    """The hash (a sha256 object, to extend) of what a spec's validated
    model is a function of: the Python version, the spec's path as given,
    the generator's files and the spec's bytes with its bases'."""
    h = hashlib.sha256()
    h.update(sys.version.encode() + b"\0" + str(spec_path).encode() + b"\0" + _codegen_digest().encode())
    h.update(spec_bytes(spec_path))
    return h


def write_cache_file(path, data: bytes):
    """Put data at path in the cache whole (a temporary renamed into
    place); a cache that cannot be written only costs the next run."""
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".tmp-", dir=path.parent)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except OSError:
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)


def load_model(spec_path, root=None):
    """The validated model of a spec (w2r.codegen.load_spec), kept in the
    build cache under a key of the spec's bytes (with its bases'), its path as given, the
    generator's files and the Python version (model_hash): an unchanged spec is not
    parsed and validated again by every `w2r-hil` process (validation
    fits the leg splines with numpy). Raises SpecInvalid as load_spec does;
    only valid models are cached. (A run reads the plain-data view of it,
    hil.specview.load_view.)"""
    import pickle
    spec_path = str(spec_path)
    path = cache_root(root) / "models" / (model_hash(spec_path).hexdigest()[:24] + ".pickle")
    try:
        return pickle.loads(path.read_bytes())
    except (OSError, EOFError, pickle.UnpicklingError, AttributeError, ImportError, TypeError):
        pass
    from w2r.codegen import load_spec
    model = load_spec(spec_path)
    write_cache_file(path, pickle.dumps(model, protocol=pickle.HIGHEST_PROTOCOL))
    return model


def input_key(spec_path, sources, headers, flags, root):
    """Cache key of a firmware build from the bytes of its inputs: the spec
    (and its file name, which the generated headers quote), the generator,
    the firmware and shim sources and headers, the flags, the compiler."""
    h = hashlib.sha256()
    h.update(_compiler_stamp().encode() + b"\0")
    h.update(os.path.basename(str(spec_path)).encode() + b"\0")
    h.update(spec_bytes(spec_path))
    h.update(_codegen_digest().encode())
    h.update(build_key(sources, headers, flags, root, compiler=False).encode())
    return h.hexdigest()[:20]


@functools.lru_cache(maxsize=None)
def _compiler_id():
    import subprocess
    try:
        r = subprocess.run([CXX, "--version"], capture_output=True, text=True, check=True)
    except (OSError, subprocess.CalledProcessError) as e:
        raise BuildError("cannot run the C++ compiler %r: %s" % (CXX, e)) from None
    return r.stdout.splitlines()[0] if r.stdout else CXX


def build_key(sources, headers, flags, root, compiler=True):
    h = hashlib.sha256()
    if compiler:
        h.update(_compiler_id().encode())
    h.update("\0".join(flags).encode())
    for path in list(sources) + list(headers):
        try:
            rel = str(path.relative_to(root))
        except ValueError:
            rel = str(path)
        h.update(b"\0" + rel.encode() + b"\0")
        h.update(path.read_bytes())
    return h.hexdigest()[:20]


def build(variant="normal", sketch=False, spec=None, root=None, jobs=None, verbose=False, model=None):
    """Build (or find in the cache) the HIL library; returns its path.

    spec: the gait YAML whose tables the firmware is built with (default:
    the repository's gait.yaml; raises w2r.codegen.SpecInvalid if invalid).
    model: that spec already loaded (spares loading it again on a miss).
    sketch=True builds the shim self-test sketch instead of the firmware.
    """
    if variant not in VARIANTS:
        raise BuildError("unknown build variant %r (use %s)" % (variant, ", ".join(VARIANTS)))
    root = Path(root) if root else repo_root()
    gen = None
    mj_inc, mj_lib, mj_version = mujoco_dist()
    if sketch:
        sources = shim_sources() + sorted(SKETCH_DIR.glob("*.cpp"))
        incs = [NATIVE_DIR, SKETCH_DIR]
        key_flags = (COMMON_FLAGS + VARIANTS[variant] + ["-I%s" % _rel(d, root) for d in incs]
                     + ["mujoco=" + mj_version])
        key = build_key(sources, _headers(incs), key_flags, root)
    else:
        spec = spec or default_spec(root)
        if not os.path.isfile(str(spec)):
            raise BuildError("%s: no such spec file" % spec)
        # with_firmware/: probes that need the firmware's core (gait trace).
        # The key's include list names the generated folder by its role:
        # its content is covered by the spec and the generator.
        sources = (shim_sources() + sorted((NATIVE_DIR / "with_firmware").glob("*.cpp"))
                   + firmware_sources(root, Path("<generated>")))
        fixed = [d for d in include_dirs(root, Path("<generated>"))]
        key_flags = (COMMON_FLAGS + VARIANTS[variant] + ["-I%s" % _rel(d, root) for d in fixed]
                     + ["mujoco=" + mj_version])
        keyed = (sources, _headers([d for d in fixed if d.is_dir()]))
        key = input_key(spec, *keyed, key_flags, root)
    out_dir = cache_root(root) / ("%s-%s%s" % (key, variant, "-sketch" if sketch else ""))
    lib = out_dir / LIB_NAME
    if lib.is_file():
        cache_trim.mark_used(lib)
        return lib
    if not sketch:
        if model is None:
            from w2r.codegen import load_spec
            model = load_spec(str(spec))
        gen = generate(spec, root, model)
        sources = (shim_sources() + sorted((NATIVE_DIR / "with_firmware").glob("*.cpp"))
                   + firmware_sources(root, gen))
        incs = include_dirs(root, gen)
    # -isystem: MuJoCo's headers are not held to this project's -Werror.
    flags = COMMON_FLAGS + VARIANTS[variant] + ["-I%s" % d for d in incs] + ["-isystem", str(mj_inc)]
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    # One builder per key at a time (parallel test workers share the cache).
    with open(out_dir.parent / (".lock-" + key), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if lib.is_file():
            cache_trim.mark_used(lib)
            return lib
        same = None if sketch else _same_code(model, *keyed, key_flags, root, variant)
        if same is not None and same.is_file():
            lib = _adopt(same, out_dir, sources)
            cache_trim.mark_used(lib)
            return lib
        tmp = Path(tempfile.mkdtemp(prefix=".tmp-", dir=out_dir.parent))
        from w2r.codegen.progress import progress
        # The first build takes seconds (LTO link included): say so on a terminal.
        what = "native build of the %s%s" % ("shim self-test" if sketch else "firmware",
                                               "" if variant == "normal" else " (%s)" % variant)
        shared = _shared_objects(root, variant, flags, gen, mj_inc, mj_version)
        try:
            with progress(what, total=len(sources) + 1, unit="steps") as advance:
                objs = _compile_all(sources, flags, tmp, jobs or os.cpu_count() or 2, verbose, advance, shared)
                # -Bsymbolic: each private copy of the library binds to its own
                # firmware globals even if another copy is loaded in the process.
                link = ([CXX, "-shared", "-Wl,-Bsymbolic", "-o", str(tmp / LIB_NAME)] + [str(o) for o in objs]
                        + VARIANTS[variant] + [str(mj_lib), "-Wl,-rpath," + str(mj_lib.parent)])
                _run(link, "linking the HIL library", verbose)
                advance()
            (tmp / "sources.txt").write_text("\n".join(str(s) for s in sources) + "\n")
            if same is not None:
                _keep(tmp / LIB_NAME, same)
            os.replace(tmp, out_dir)
        finally:
            if tmp.exists():
                shutil.rmtree(tmp, ignore_errors=True)
    try:
        cache_trim.trim(cache_root(root), LIB_NAME)
    except OSError:
        pass      # a cache that cannot be trimmed only takes more room
    return lib


def _same_code(model, sources, headers, key_flags, root, variant):
    """Where the library of this firmware code is kept under a second key:
    the tables as rendered with a fixed source name (the spec's file name
    is quoted in their comments only), the other sources and headers, the
    flags and the compiler. Two specs that differ only in what the firmware
    does not compile in (the twin's plant, a fit's provenance notes, their
    file names) then share one library instead of compiling and linking
    the same code twice: the input key (build_key, input_key) is what
    a hit is found by without rendering; this one is looked up on its miss
    only (a render, ~10 ms, against seconds of compiling)."""
    from w2r.codegen.render import render_all

    from .specview import full_model
    files, _, _ = render_all(full_model(model), "<spec>")
    h = hashlib.sha256()
    h.update(_compiler_stamp().encode() + b"\0")
    for name in sorted(files):
        h.update(name.encode() + b"\0" + files[name].encode() + b"\0")
    h.update(build_key(sources, headers, key_flags, root, compiler=False).encode())
    return cache_root(root) / "libs" / ("%s-%s.so" % (h.hexdigest()[:20], variant))


def _keep(built, same):
    """Put a just-linked library where _same_code finds it (a hard link, a
    copy where links are refused); a cache that cannot be written only
    costs a later build."""
    part = same.parent / (".tmp-%d-%s" % (os.getpid(), same.name))
    try:
        same.parent.mkdir(parents=True, exist_ok=True)
        try:
            os.link(built, part)
        except OSError:
            shutil.copyfile(built, part)
        os.replace(part, same)
    except OSError:
        pass
    finally:
        if part.exists():
            part.unlink()


def _adopt(same, out_dir, sources):
    """out_dir holding the library kept at same (the same code under
    another input key), whole or not at all."""
    tmp = Path(tempfile.mkdtemp(prefix=".tmp-", dir=out_dir.parent))
    try:
        try:
            os.link(same, tmp / LIB_NAME)
        except OSError:
            shutil.copyfile(same, tmp / LIB_NAME)
        (tmp / "sources.txt").write_text("\n".join(str(s) for s in sources) + "\n")
        os.replace(tmp, out_dir)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return out_dir / LIB_NAME


def _rel(path, root):
    try:
        return str(Path(path).relative_to(root))
    except ValueError:
        return str(path)


# Sources that include MuJoCo's headers, which need C++17 in C++ mode; the
# firmware and the rest of the shim stay C++11 (what avr-gcc builds them as).
CXX17_SOURCES = ("twin.cpp",)


def _src_flags(src, flags):
    if src.name in CXX17_SOURCES and src.parent == NATIVE_DIR:
        return ["-std=c++17" if f == "-std=c++11" else f for f in flags]
    return flags


def _shared_objects(root, variant, flags, gen, mj_inc, mj_version):
    """{shim source: (its object in the cache, the flags it is compiled with)}.

    The shim (hil/native/*.cpp, most of a build's compile time) includes
    nothing generated from a spec and no firmware header, so its objects
    are the same for every spec and for the self-test sketch: they are
    compiled with hil/native/ alone on the include path (a shim file that
    included anything else would fail to build, not be shared wrongly)
    and kept under objects/, keyed by the compiler, the flags, the source
    and every header the shim can see. A build for another spec (or
    another checkout of the same sources, or the sketch) then compiles
    only its own sources and links. gen: unused (the shim never sees it)."""
    at = next((i for i, f in enumerate(flags) if f.startswith("-I") or f == "-isystem"), len(flags))
    shim_flags = [f for f in flags[:at] if not f.startswith("-I")] + ["-I%s" % NATIVE_DIR] + \
        [f for f in flags[at:] if not f.startswith("-I")]
    headers = build_key([], _headers([NATIVE_DIR]), [], root, compiler=False)
    out = {}
    for src in shim_sources():
        src_flags = _src_flags(src, shim_flags)
        masked = [_rel(f[2:], root) if f.startswith("-I") else "<mujoco>" if f == str(mj_inc) else f
                  for f in src_flags]
        key = build_key([src], [], [_compiler_stamp(), "mujoco=" + mj_version, headers] + masked, root,
                        compiler=False)
        out[src] = (cache_root(root) / "objects" / ("%s-%s-%s.o" % (src.stem, variant, key)), src_flags)
    return out


def _compile_all(sources, flags, tmp, jobs, verbose, advance=lambda: None, shared=None):
    """Objects of sources, compiled jobs at a time; shared: sources whose
    object is kept in the cache (_shared_objects), used from there if present."""
    import subprocess
    shared = shared or {}
    objs, running, keep = [], [], []
    for i, src in enumerate(sources):
        obj = tmp / ("%02d_%s.o" % (i, src.stem))
        src_flags = _src_flags(src, flags)
        if src in shared:
            kept, src_flags = shared[src]
            if kept.is_file():
                objs.append(kept)
                advance()
                continue
            keep.append((obj, kept))
        cmd = [CXX] + src_flags + ["-c", str(src), "-o", str(obj)]
        if verbose:
            print(" ".join(cmd), file=sys.stderr)
        running.append((src, subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                              text=True)))
        objs.append(obj)
        if len(running) >= jobs:
            _wait(running.pop(0))
            advance()
    for item in running:
        _wait(item)
        advance()
    for obj, kept in keep:
        kept.parent.mkdir(parents=True, exist_ok=True)
        part = kept.parent / (".tmp-%d-%s" % (os.getpid(), kept.name))
        try:
            shutil.copyfile(obj, part)
            os.replace(part, kept)       # whole or not at all; equal racing writers are fine
        finally:
            if part.exists():
                part.unlink()
    return objs


def _wait(item):
    src, proc = item
    out, _ = proc.communicate()
    if proc.returncode != 0:
        raise BuildError("compiling %s failed:\n%s" % (src, out.strip()))


def _run(cmd, what, verbose):
    import subprocess
    if verbose:
        print(" ".join(cmd), file=sys.stderr)
    r = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    if r.returncode != 0:
        raise BuildError("%s failed:\n%s" % (what, r.stdout.strip()))


def sanitizer_env(base=None):
    """Environment for a Python process that loads the asan variant via ctypes.

    The ASan runtime must be the first library loaded, hence LD_PRELOAD;
    leak checking is off because the interpreter itself never frees some
    memory, and any report makes the process exit non-zero.
    """
    import subprocess
    env = dict(os.environ if base is None else base)
    libs = []
    for name in ("libasan.so", "libubsan.so"):
        r = subprocess.run([CXX, "-print-file-name=" + name], capture_output=True, text=True)
        path = r.stdout.strip()
        if not path or not os.path.isabs(path):
            raise BuildError("the compiler has no %s (needed for the sanitizer build)" % name)
        libs.append(os.path.realpath(path))
    env["LD_PRELOAD"] = " ".join(libs)
    env["ASAN_OPTIONS"] = "detect_leaks=0:abort_on_error=0:exitcode=86"
    env["UBSAN_OPTIONS"] = "print_stacktrace=1:halt_on_error=1:exitcode=87"
    return env


def main(argv=None):
    ap = argparse.ArgumentParser(description="Build the HIL library (cached).")
    ap.add_argument("--variant", choices=sorted(VARIANTS), default="normal")
    ap.add_argument("--sketch", action="store_true", help="build the shim self-test sketch")
    ap.add_argument("--gait", help="spec to build the firmware for (default: gait.yaml)")
    ap.add_argument("-v", "--verbose", action="store_true")
    args = ap.parse_args(argv)
    try:
        print(build(args.variant, sketch=args.sketch, spec=args.gait, verbose=args.verbose))
    except BuildError as e:
        print("w2r-hil build: %s" % e, file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
