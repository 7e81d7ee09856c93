#!/usr/bin/env python3
"""The real-target build: the firmware for the ATmega4809 exactly as
`pio run -e uno_wifi_rev2` compiles and links it, without PlatformIO.

PlatformIO cannot download its megaAVR platform on every machine (and not in
CI), so this script builds the same program from the same inputs:

- the flags come from where PlatformIO takes them: our platformio.ini
  (board, build_flags, build_unflags, board_build.* overrides), the board
  file (boards/uno_wifi_rev2.json: mcu, f_cpu, extra_flags, the .text start,
  the size limits) and PlatformIO's own builder scripts
  (builder/frameworks/_bare.py and arduino.py), which are executed here
  against a recording environment instead of SCons, so no list of their
  flags is kept a second time in this file;
- the sources are the ones PlatformIO compiles: firmware/src (with the
  generated tables), the library in firmware/lib, the core libraries our
  sources include (SPI), the variant and the core.

Only two things differ, both stated in the size line:
- our own sources are compiled without the builder's `-w` and with
  `-Werror` (PlatformIO's `-w` silences every warning, ours included; the
  issue a warning hides on a 16-bit int is exactly what we want to see);
- where the compiler has no ATmega4809 support (Debian's avr-gcc 5.4 knows
  the avrxmega3 core only), a device-specs file written from iom4809.h's
  memory map and firmware/avr4809/crt4809.S stand in for the device files
  PlatformIO's toolchain (avr-gcc 7.3) ships; the avr-libc 2.2 headers give
  avr/iom4809.h.

Where the inputs are found: $W2R_VENDOR (a folder holding
ArduinoCore-megaavr/, platform-atmelmegaavr/ and avr-libc-2.2.0/, as
../shared/vendor does in CI), else PlatformIO's own package folders under
~/.platformio. The compiler: $W2R_AVR_GCC_BIN (a bin/ folder), else
PlatformIO's toolchain-atmelavr, else avr-gcc on PATH.

Results are cached by the hash of every input under ~/.cache/w2r/avr4809 (or $W2R_CACHE/avr4809),
so an unchanged tree links nothing twice.

    python firmware/avr4809/build.py            build, print the size line
    python firmware/avr4809/build.py --json     the report as JSON
"""
from __future__ import annotations

import argparse
import configparser
import hashlib
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
import types
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import elfcheck  # noqa: E402  (beside this script; it runs as a file, not a package)

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent
ENV_NAME = "uno_wifi_rev2"
SRC_EXT = (".c", ".cpp", ".S")


class BuildError(Exception):
    """One sentence for the user; the build stops and prints it."""


# --------------------------------------------------------------------------
# Where the inputs are


class Inputs:
    """Paths of the core, the platform's builder and board files, the
    device headers, and the compiler."""

    def __init__(self) -> None:
        vendor = os.environ.get("W2R_VENDOR")
        pio = Path(os.environ.get("PLATFORMIO_CORE_DIR", Path.home() / ".platformio"))
        if vendor:
            v = Path(vendor).expanduser()
            v = v if v.is_absolute() else ROOT / v  # as the tests read it: relative to the project
            self.framework = v / "ArduinoCore-megaavr"
            self.platform = v / "platform-atmelmegaavr"
            self.libc_include = v / "avr-libc-2.2.0" / "include"
            where = f"W2R_VENDOR={vendor}"
        else:
            self.framework = pio / "packages" / "framework-arduino-megaavr"
            self.platform = pio / "platforms" / "atmelmegaavr"
            self.libc_include = pio / "packages" / "toolchain-atmelavr" / "avr" / "include"
            where = f"{pio}/packages/framework-arduino-megaavr"
        if not (self.framework / "cores" / "arduino" / "Arduino.h").is_file():
            raise BuildError(
                f"the ArduinoCore-megaavr core is missing ({where} has no cores/arduino/Arduino.h): "
                "set W2R_VENDOR to a folder holding ArduinoCore-megaavr/, platform-atmelmegaavr/ "
                "and avr-libc-2.2.0/, or install PlatformIO's atmelmegaavr platform "
                "(`pio pkg install -p atmelmegaavr`)")
        if not (self.platform / "builder" / "frameworks" / "_bare.py").is_file():
            raise BuildError(f"PlatformIO's atmelmegaavr builder is missing ({self.platform}/builder/frameworks/_bare.py)")
        bindir = os.environ.get("W2R_AVR_GCC_BIN")
        if not bindir and (pio / "packages" / "toolchain-atmelavr" / "bin" / "avr-gcc").is_file():
            bindir = str(pio / "packages" / "toolchain-atmelavr" / "bin")
        gcc = shutil.which("avr-gcc", path=bindir) if bindir else shutil.which("avr-gcc")
        if not gcc:
            raise BuildError("avr-gcc was not found (apt-get install gcc-avr avr-libc, or set W2R_AVR_GCC_BIN)")
        self.bin = Path(gcc).parent

    def tool(self, name: str) -> str:
        return str(self.bin / name)


# --------------------------------------------------------------------------
# The configuration PlatformIO would use


def read_pio_env(ini: Path) -> dict:
    """The [env:uno_wifi_rev2] options of platformio.ini, as PlatformIO
    reads them (multi-line values, ';' comments)."""
    cp = configparser.ConfigParser(interpolation=None, inline_comment_prefixes=(";",),
                                   comment_prefixes=(";", "#"))
    try:
        cp.read_string(ini.read_text())
    except (OSError, configparser.Error) as e:
        raise BuildError(f"{ini}: cannot be read as PlatformIO's project file ({e})") from None
    section = f"env:{ENV_NAME}"
    if section not in cp:
        raise BuildError(f"{ini}: has no [{section}] section")
    return dict(cp[section])


def split_flags(value: str) -> list[str]:
    return shlex.split(value.replace("\n", " ")) if value else []


class Board:
    """The board file with platformio.ini's board_<section>.<key> overrides,
    looked up by dotted path as PlatformIO's BoardConfig does."""

    def __init__(self, path: Path, overrides: dict) -> None:
        try:
            self.data = json.loads(path.read_text())
        except (OSError, ValueError) as e:
            raise BuildError(f"{path}: the board file cannot be read ({e})") from None
        self.path = path
        for key, value in overrides.items():
            if key.startswith("board_") and "." in key:
                section, _, rest = key[len("board_"):].partition(".")
                node = self.data.setdefault(section, {})
                *parents, leaf = rest.split(".")
                for p in parents:
                    node = node.setdefault(p, {})
                node[leaf] = value

    def get(self, path: str, default=None):
        node = self.data
        for part in path.split("."):
            if not isinstance(node, dict) or part not in node:
                return default
            node = node[part]
        return node

    def __contains__(self, path: str) -> bool:
        return self.get(path, _MISSING) is not _MISSING


_MISSING = object()


class _BuiltLibrary(str):
    """What BuildLibrary hands back for LIBS: an archive this build makes."""


class RecordingEnv:
    """Just enough of PlatformIO's SCons environment for the platform's
    framework scripts to run and leave their flags behind."""

    def __init__(self, inputs: Inputs, board: Board, pio: dict) -> None:
        self.vars: dict[str, object] = {}
        self.inputs = inputs
        self.board = board
        self.pio = pio
        self.sources: list[tuple[str, Path]] = []  # ("objects" | "library", dir)

    # SCons environment methods the scripts call
    def Append(self, **kw):
        for k, v in kw.items():
            self.vars.setdefault(k, [])
            self.vars[k] = list(self.vars[k]) + (list(v) if isinstance(v, (list, tuple)) else [v])

    def Prepend(self, **kw):
        for k, v in kw.items():
            self.vars[k] = (list(v) if isinstance(v, (list, tuple)) else [v]) + list(self.vars.get(k, []))

    def Replace(self, **kw):
        self.vars.update(kw)

    def get(self, key, default=None):
        return self.vars.get(key, default)

    def __getitem__(self, key):
        return self.vars[key]

    def __contains__(self, key):
        return key in self.vars

    def subst(self, text: str) -> str:
        values = {
            "BOARD": self.pio.get("board", ENV_NAME),
            "BOARD_MCU": self.board.get("build.mcu", ""),
            "BOARD_F_CPU": self.board.get("build.f_cpu", ""),
            "UPLOAD_PROTOCOL": self.pio.get("upload_protocol") or self.board.get("upload.protocol", ""),
            "PIOFRAMEWORK": self.pio.get("framework", ""),
            "PROJECT_DIR": str(ROOT),
            "BUILD_DIR": "$BUILD_DIR",
        }
        return re.sub(r"\$\{?([A-Z_]+)\}?", lambda m: str(values.get(m.group(1), m.group(0))), text)

    def BoardConfig(self):
        return self.board

    def PioPlatform(self):
        inputs = self.inputs

        class Platform:
            def get_package_dir(self, name):
                return str(inputs.framework) if name == "framework-arduino-megaavr" else None

            def get_package_version(self, name):
                return "0.0.0"

        return Platform()

    def SConscript(self, name, exports=None):
        run_builder_script(self, self.inputs.platform / "builder" / "frameworks" / name)

    def BuildSources(self, dest, src):
        self.sources.append(("objects", Path(self.subst(src))))

    def BuildLibrary(self, dest, src):
        self.sources.append(("library", Path(self.subst(src))))
        return _BuiltLibrary(src)  # linked from its archive, not by -l


def run_builder_script(env: RecordingEnv, path: Path) -> None:
    scons = types.ModuleType("SCons")
    script = types.ModuleType("SCons.Script")
    script.DefaultEnvironment = lambda: env
    script.Import = lambda *names: None
    scons.Script = script
    saved = {k: sys.modules.get(k) for k in ("SCons", "SCons.Script")}
    sys.modules.update({"SCons": scons, "SCons.Script": script})
    try:
        code = compile(path.read_text(), str(path), "exec")
        exec(code, {"__name__": "pio_builder", "__file__": str(path), "env": env})
    except BuildError:
        raise
    except Exception as e:  # an upstream script this shim cannot run
        raise BuildError(f"{path}: PlatformIO's builder script could not be read here ({type(e).__name__}: {e})") from None
    finally:
        for k, v in saved.items():
            if v is None:
                sys.modules.pop(k, None)
            else:
                sys.modules[k] = v


def _define(d) -> str:
    if isinstance(d, (list, tuple)):
        name, value = d
        return f"-D{name}={value}".replace('\\"', '"')
    return f"-D{d}"


class Config:
    """Every flag of the build, in the order PlatformIO passes them."""

    def __init__(self, inputs: Inputs) -> None:
        self.pio = read_pio_env(ROOT / "platformio.ini")
        board_name = self.pio.get("board", "")
        board_file = inputs.platform / "boards" / f"{board_name}.json"
        if not board_file.is_file():
            raise BuildError(f"platformio.ini: board = {board_name!r} has no board file in {inputs.platform / 'boards'}")
        self.board = Board(board_file, self.pio)
        env = RecordingEnv(inputs, self.board, self.pio)
        run_builder_script(env, inputs.platform / "builder" / "frameworks" / "arduino.py")
        v = env.vars
        self.mcu = self.board.get("build.mcu")
        self.f_cpu = self.board.get("build.f_cpu")
        self.flash_max = int(self.board.get("upload.maximum_size"))
        self.ram_max = int(self.board.get("upload.maximum_ram_size"))
        self.text_start = next((f.rsplit("=", 1)[1] for f in v.get("LINKFLAGS", [])
                                if isinstance(f, str) and "--section-start=.text=" in f), "0x0")

        build_flags = split_flags(self.pio.get("build_flags", ""))
        self.unflags = set(split_flags(self.pio.get("build_unflags", "")))
        # build_flags as PlatformIO's ParseFlags sorts them: -I into the
        # include path (relative to the project), -D into the defines,
        # -Wl, into the link, the rest into CCFLAGS (C, C++ and assembler).
        extra_inc, extra_def, extra_cc, extra_link = [], [], [], []
        it = iter(build_flags)
        for f in it:
            if f == "-I":
                extra_inc.append(str((ROOT / next(it)).resolve()))
            elif f.startswith("-I"):
                extra_inc.append(str((ROOT / f[2:]).resolve()))
            elif f.startswith("-D"):
                extra_def.append(f)
            elif f.startswith("-Wl,"):
                extra_link.append(f)
            else:
                extra_cc.append(f)
        board_extra = split_flags(self.board.get("build.extra_flags", ""))
        self.board_extra_flags = board_extra

        defines = [_define(d) for d in v.get("CPPDEFINES", [])] + board_extra + extra_def
        self.includes = [str(Path(env.subst(p))) for p in v.get("CPPPATH", [])]
        self.variant_dirs = [p for kind, p in env.sources if kind == "objects"]
        self.core_dirs = [p for kind, p in env.sources if kind == "library"]
        self.includes += [str(p) for p in self.variant_dirs]
        self.lib_dirs = [Path(env.subst(p)) for p in v.get("LIBSOURCE_DIRS", [])]
        self.extra_includes = extra_inc

        def clean(flags):
            return [env.subst(f) for f in flags if env.subst(f) not in self.unflags]

        self.defines = clean(defines)
        self.ccflags = clean(list(v.get("CCFLAGS", [])) + extra_cc)
        self.cflags = clean(v.get("CFLAGS", []))
        self.cxxflags = clean(v.get("CXXFLAGS", []))
        self.asflags = clean(list(v.get("ASFLAGS", [])) + list(v.get("ASPPFLAGS", [])))
        self.linkflags = clean(list(v.get("LINKFLAGS", [])) + extra_link)
        self.libs = [f"-l{lib}" for lib in v.get("LIBS", []) if not isinstance(lib, _BuiltLibrary)]

    def summary(self) -> dict:
        return {k: getattr(self, k) for k in (
            "mcu", "f_cpu", "flash_max", "ram_max", "text_start", "defines", "ccflags",
            "cflags", "cxxflags", "asflags", "linkflags", "libs", "board_extra_flags", "extra_includes")}


# --------------------------------------------------------------------------
# The device files a compiler without ATmega4809 support lacks


def header_value(header: str, name: str) -> int:
    m = re.search(rf"#\s*define\s+{name}\s+\((0x[0-9A-Fa-f]+|\d+)\)", header)
    if not m:
        raise BuildError(f"avr/iom4809.h: no {name} (the memory map the device files need)")
    return int(m.group(1), 0)


def compiler_knows(inputs: Inputs, mcu: str) -> bool:
    r = subprocess.run([inputs.tool("avr-gcc"), f"-mmcu={mcu}", "-E", "-x", "c", "-", "-o", os.devnull],
                       input="", capture_output=True, text=True)
    return r.returncode == 0


def write_device_files(inputs: Inputs, cfg: Config, dev: Path) -> list[str]:
    """A device-specs file and start-up object for `-mmcu=atmega4809` on a
    compiler that knows only its core (avrxmega3); returns the flags that
    make the compiler find them."""
    header_path = inputs.libc_include / "avr" / "iom4809.h"
    try:
        header = header_path.read_text()
    except OSError:
        raise BuildError(f"{header_path}: missing (the avr-libc 2.2 headers with the ATmega4809's register map)") from None
    sram = header_value(header, "INTERNAL_SRAM_START")
    sram_size = header_value(header, "INTERNAL_SRAM_SIZE")
    mapped = header_value(header, "MAPPED_PROGMEM_START")
    flash = header_value(header, "PROGMEM_SIZE")
    specs = dev / "device-specs"
    specs.mkdir(parents=True, exist_ok=True)
    # The same fields avr-gcc's own generated specs carry for an avrxmega3
    # device (see its specs-attiny3217), with this chip's data start and,
    # for the linker script's avrxmega3 defaults, its flash mapping
    # (.rodata is read through the data space at 0x4000, not 0x8000) and
    # region sizes, so an overflow is a link error.
    (specs / f"specs-{cfg.mcu}").write_text(
        "# ATmega4809 on an avrxmega3-only avr-gcc: written by firmware/avr4809/build.py\n"
        "# from avr/iom4809.h's memory map.\n\n"
        f"*avrlibc_startfile:\n\tcrt{cfg.mcu}.o%s\n\n"
        "*avrlibc_devicelib:\n\n\n"
        "*cc1_n_flash:\n\t%{!mn-flash=*:-mn-flash=1}\n\n"
        "*cc1_rmw:\n\t%{mrmw}\n\n"
        "*cc1_errata_skip:\n\t%{!mskip-bug: -mno-skip-bug}\n\n"
        "*cc1_absdata:\n\t%{mabsdata}\n\n"
        "*asm_arch:\n\t-mmcu=avrxmega3\n\n"
        "*asm_relax:\n\t%{mrelax:--mlink-relax} \n\n"
        "*asm_rmw:\n\t%{mrmw}\n\n"
        "*asm_errata_skip:\n\t%{!mskip-bug: -mno-skip-bug}\n\n"
        "*link_pmem_wrap:\n\n\n"
        "*link_relax:\n\t%{mrelax:--relax} \n\n"
        "*link_arch:\n\t%{mmcu=*:-m%*} \n\n"
        f"*link_data_start:\n\t-Tdata 0x{0x800000 + sram:x} --defsym=__DATA_REGION_LENGTH__=0x{sram_size:x} "
        f"--defsym=__TEXT_REGION_LENGTH__=0x{flash:x} --defsym=__RODATA_PM_OFFSET__=0x{mapped:x}\n\n"
        "*link_text_start:\n\n\n"
        "*self_spec:\n\t%<mmcu=* -mmcu=avrxmega3 %<mshort-calls %<msp8\n\n"
        f"*cpp:\n\t-D__AVR_ATmega4809__ -D__AVR_DEVICE_NAME__={cfg.mcu}\n\n")
    flags = [f"-B{dev}", "-isystem", str(inputs.libc_include)]
    run([inputs.tool("avr-gcc"), *flags, f"-mmcu={cfg.mcu}", "-c", str(HERE / "crt4809.S"),
         "-o", str(dev / f"crt{cfg.mcu}.o")], what="the start-up object (crt4809.S)")
    # compiled against the compiler's own (older) headers: it bridges to them
    run([inputs.tool("avr-gcc"), f"-B{dev}", f"-mmcu={cfg.mcu}", "-Os", "-c", str(HERE / "libm_bridge.c"),
         "-o", str(dev / "libm_bridge.o")], what="libm_bridge.c")
    run([inputs.tool("avr-gcc-ar"), "rc", str(dev / "libw2r_bridge.a"), str(dev / "libm_bridge.o")],
        what="libw2r_bridge.a")
    return flags


# --------------------------------------------------------------------------
# Compiling


def run(cmd: list[str], what: str) -> str:
    r = subprocess.run(cmd, capture_output=True, text=True)
    out = (r.stdout + r.stderr).strip()
    if r.returncode != 0:
        raise BuildError(f"{what} failed to build:\n{out}")
    return out


def sources_in(folder: Path, recursive: bool = True) -> list[Path]:
    pattern = "**/*" if recursive else "*"
    return sorted(p for p in folder.glob(pattern) if p.suffix in SRC_EXT and p.is_file())


def included_libraries(cfg: Config, ours: list[Path]) -> list[Path]:
    """The framework libraries our sources include, found the way
    PlatformIO's library finder does: a library whose src/ (or root) holds
    the included header."""
    includes = set()
    for src in ours:
        includes.update(re.findall(r'#\s*include\s*[<"]([^>"]+)[>"]', src.read_text(errors="replace")))
    found = []
    for libs in cfg.lib_dirs:
        for lib in sorted(p for p in libs.iterdir() if p.is_dir()):
            root = lib / "src" if (lib / "src").is_dir() else lib
            if any((root / inc).is_file() for inc in includes):
                found.append(root)
    return found


class Builder:
    def __init__(self, inputs: Inputs, cfg: Config, out: Path, jobs: int, extra: list[Path] = (),
                 framework_objects: Path | None = None, our_objects: Path | None = None) -> None:
        self.inputs, self.cfg, self.out, self.jobs = inputs, cfg, out, jobs
        self.extra = list(extra)
        # where the core's, the variant's and the libraries' objects are
        # kept between builds (they depend on the framework and the flags,
        # not on our sources): a changed firmware recompiles only itself
        self.framework_objects = framework_objects
        # where our own sources' objects are kept, under the key of the
        # whole tree without probes (input_hash): a probe's build compiles
        # the probe and links, the firmware around it is the tree's
        self.our_objects = our_objects
        self.device_flags: list[str] = []

    def flags_for(self, src: Path, ours: bool, includes: list[str]) -> list[str]:
        cfg = self.cfg
        cc = list(cfg.ccflags)
        if ours:
            # PlatformIO's -w hides every warning; ours are errors instead.
            cc = [f for f in cc if f != "-w"] + ["-Werror"]
        inc = []
        for d in includes:
            inc += ["-I", d]
        if src.suffix == ".S":
            lang = cfg.asflags
        elif src.suffix == ".c":
            lang = cfg.cflags
        else:
            lang = cfg.cxxflags
        return [*self.device_flags, *lang, *cc, *cfg.defines, *inc]

    def compile_all(self, jobs: list[tuple[Path, Path, bool, list[str], bool]]) -> None:
        def one(job):
            src, obj, ours, includes, kept = job
            if obj.is_file() and kept:
                return src, 0, ""  # kept from an earlier build of the same inputs and flags
            obj.parent.mkdir(parents=True, exist_ok=True)
            tmp = obj.with_name(f".{obj.name}.{os.getpid()}.tmp")
            tool = "avr-g++" if src.suffix == ".cpp" else "avr-gcc"
            cmd = [self.inputs.tool(tool), *self.flags_for(src, ours, includes), "-c", str(src), "-o", str(tmp)]
            r = subprocess.run(cmd, capture_output=True, text=True)
            if r.returncode == 0:
                os.replace(tmp, obj)
            else:
                tmp.unlink(missing_ok=True)
            return src, r.returncode, (r.stdout + r.stderr).strip()

        with ThreadPoolExecutor(max_workers=self.jobs) as pool:
            results = list(pool.map(one, jobs))
        failed = [(s, out) for s, rc, out in results if rc != 0]
        if failed:
            src, out = failed[0]
            raise BuildError(f"{src} does not compile for the {self.cfg.mcu}:\n{out}")

    def archive(self, name: str, objs: list[Path]) -> Path:
        lib = self.out / f"lib{name}.a"
        lib.unlink(missing_ok=True)
        if objs:
            run([self.inputs.tool("avr-gcc-ar"), "rc", str(lib), *map(str, objs)], what=f"lib{name}.a")
        return lib

    def build(self) -> dict:
        cfg, out = self.cfg, self.out
        bridge_libs: list[str] = []
        if not compiler_knows(self.inputs, cfg.mcu):
            self.device_flags = write_device_files(self.inputs, cfg, out / "device")
            bridge_libs = [str(out / "device" / "libw2r_bridge.a")]
            bridge = True
        else:
            bridge = False
        fw_src = ROOT / "firmware" / "src"
        fw_libs = sorted(p for p in (ROOT / "firmware" / "lib").iterdir() if (p / "src").is_dir())
        ours_src = sources_in(fw_src)
        ours_lib = {lib.name: sources_in(lib / "src") for lib in fw_libs}
        ours_all = ours_src + [s for v in ours_lib.values() for s in v]
        headers = [p for p in fw_src.rglob("*.h")] + [p for lib in fw_libs for p in (lib / "src").rglob("*.h")]
        fw_libraries = included_libraries(cfg, ours_all + headers)
        base_inc = cfg.includes + cfg.extra_includes
        lib_inc = [str(p) for p in fw_libraries] + [str(lib / "src") for lib in fw_libs]
        ours_inc = [str(fw_src)] + base_inc + lib_inc

        jobs, groups, placed = [], {}, []

        def add(group, src, base, ours, inc):
            where = (self.our_objects if ours and src not in self.extra else None if ours else
                     self.framework_objects)
            rel = Path(group) / (str(src.relative_to(base)) + ".o")
            obj = (where or out / "obj") / rel
            jobs.append((src, obj, ours, inc, where is not None))
            if ours and where is not None:
                # the build's own obj/ holds every object of ours all the
                # same (what its checks read), linked from where it is kept
                placed.append((obj, out / "obj" / rel))
                obj = out / "obj" / rel
            groups.setdefault(group, []).append(obj)

        for s in ours_src:
            add("src", s, fw_src, True, ours_inc)
        for s in self.extra:  # a probe: compiled and linked as one of our sources
            add("src", s, s.parent, True, ours_inc)
        for name, srcs in ours_lib.items():
            for s in srcs:
                add(f"lib_{name}", s, ROOT / "firmware" / "lib" / name, True, ours_inc)
        for lib in fw_libraries:
            for s in sources_in(lib):
                add(f"fwlib_{lib.parent.name if lib.name == 'src' else lib.name}", s, lib, False,
                    base_inc + [str(lib)])
        for d in cfg.variant_dirs:
            for s in sources_in(d):
                add("variant", s, d, False, base_inc)
        for d in cfg.core_dirs:
            for s in sources_in(d):
                add("FrameworkArduino", s, d, False, base_inc)
        self.compile_all(jobs)
        for kept, obj in placed:
            obj.parent.mkdir(parents=True, exist_ok=True)
            try:
                os.link(kept, obj)
            except OSError:
                shutil.copyfile(kept, obj)

        objects = groups.get("src", []) + groups.get("variant", [])
        libs = [self.archive(g, objs) for g, objs in groups.items() if g not in ("src", "variant")]
        elf = out / "firmware.elf"
        su_dir = out / "stack"
        su_dir.mkdir(exist_ok=True)
        link = [self.inputs.tool("avr-g++"), *self.device_flags, *cfg.linkflags,
                # the deepest stack frame of every function as compiled at
                # link time (LTO), for the stack budget
                "-Wl,-Map," + str(out / "firmware.map"),
                "-o", str(elf), *map(str, objects),
                "-Wl,--start-group", *map(str, libs), *cfg.libs, *bridge_libs, "-Wl,--end-group"]
        link_out = run(link, what="the link")
        if re.search(r"\bwarning\b", link_out):
            raise BuildError(f"the link gave warnings:\n{link_out}")
        run([self.inputs.tool("avr-objcopy"), "-O", "ihex", "-R", ".eeprom", str(elf), str(out / "firmware.hex")],
            what="firmware.hex")
        sizes = section_sizes(self.inputs, elf)
        flash = sizes.get(".text", 0) + sizes.get(".data", 0) + sizes.get(".rodata", 0)
        ram = sizes.get(".data", 0) + sizes.get(".bss", 0) + sizes.get(".noinit", 0)
        version = run([self.inputs.tool("avr-gcc"), "-dumpversion"], what="avr-gcc -dumpversion").strip()
        checks = elfcheck.check(self.inputs.tool, elf, cfg.ram_max, ram, out)
        return {**checks, "gait_flash": gait_flash(self.inputs, elf),
            "elf": str(elf), "flash": flash, "flash_max": cfg.flash_max, "ram": ram, "ram_max": cfg.ram_max,
            "sections": sizes, "compiler": f"avr-gcc {version}",
            "device_files": "walk2roll's specs + crt4809.S (compiler has no atmega4809)" if bridge else "compiler's own",
            "config": cfg.summary(),
        }


def gait_flash(inputs: Inputs, elf: Path) -> dict:
    """The flash the generated gait takes in this ELF: each guard_N's bytes
    and the TRANSITIONS table's, for w2r-codegen's flash budget (a spec's
    guards are code, so their cost is only known from a real build)."""
    out = run([inputs.tool("avr-nm"), "-S", "-C", str(elf)], what="avr-nm")
    guards, table = {}, None
    for line in out.splitlines():
        m = re.match(r"[0-9a-f]+ ([0-9a-f]+) \w (.*)$", line)
        if not m:
            continue
        g = re.search(r"\bgait::.*\bguard_(\d+)\(", m.group(2))
        if g:
            guards[int(g.group(1))] = int(m.group(1), 16)
        elif m.group(2) == "w2r::gait::TRANSITIONS":
            table = int(m.group(1), 16)
    return {"guard_bytes": [guards[i] for i in sorted(guards)], "transitions_bytes": table}


def section_sizes(inputs: Inputs, elf: Path) -> dict:
    out = run([inputs.tool("avr-size"), "-A", "-d", str(elf)], what="avr-size")
    sizes = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[0].startswith(".") and parts[1].isdigit():
            sizes[parts[0]] = int(parts[1])
    return sizes


# --------------------------------------------------------------------------
# The cache


def input_hash(inputs: Inputs, cfg: Config, extra: list[Path]) -> str:
    h = hashlib.sha256()
    for p in extra:
        h.update(b"extra\0" + p.name.encode() + b"\0" + p.read_bytes())
    h.update(json.dumps(cfg.summary(), sort_keys=True).encode())
    h.update(run([inputs.tool("avr-gcc"), "--version"], what="avr-gcc --version").encode())
    folders = [ROOT / "firmware" / "src", ROOT / "firmware" / "lib", HERE, inputs.framework / "cores",
               inputs.framework / "variants", inputs.framework / "libraries", inputs.libc_include / "avr",
               inputs.platform / "builder", inputs.platform / "boards"]
    for folder in folders:
        for p in sorted(folder.rglob("*")):
            if p.is_file() and "__pycache__" not in p.parts:
                h.update(str(p.relative_to(folder)).encode() + b"\0" + p.read_bytes() + b"\0")
    h.update((ROOT / "platformio.ini").read_bytes())
    return h.hexdigest()[:16]


def framework_hash(inputs: Inputs, cfg: Config) -> str:
    """What the framework's objects depend on: its sources, the device
    headers, the compiler and the flags (our include folders by the names
    of the headers they hold, which could shadow a core header)."""
    h = hashlib.sha256()
    summary = cfg.summary()
    summary.pop("extra_includes")
    h.update(json.dumps(summary, sort_keys=True).encode())
    h.update(run([inputs.tool("avr-gcc"), "--version"], what="avr-gcc --version").encode())
    for d in cfg.extra_includes:
        h.update(" ".join(sorted(p.name for p in Path(d).glob("*.h"))).encode())
    for folder in (inputs.framework / "cores", inputs.framework / "variants", inputs.framework / "libraries",
                   inputs.libc_include / "avr", HERE):
        for p in sorted(folder.rglob("*")):
            if p.is_file() and "__pycache__" not in p.parts:
                h.update(str(p.relative_to(folder)).encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def cache_root() -> Path:
    # The shared build cache's rule (w2r.hil.build.shared_cache: $W2R_CACHE,
    # else $XDG_CACHE_HOME/w2r): the test suite pins W2R_CACHE and gives
    # each worker a fresh XDG_CACHE_HOME, which left every worker building
    # the core and the firmware again (about 40 s of CPU each).
    base = os.environ.get("W2R_CACHE") or os.path.join(os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache"), "w2r")
    return Path(base) / "avr4809"


def build(jobs: int | None = None, use_cache: bool = True, extra: list[Path] = (), debug_info: bool = False) -> dict:
    inputs = Inputs()
    cfg = Config(inputs)
    if debug_info:
        # For the simulator's per-section cycle count (firmware/avr4809/sim.py):
        # -gdwarf-4 adds DWARF (avr-gcc 5.4's plain -g is STABS, without inlining) (addr2line -i names the inlined function of every
        # address) and, by GCC's rule, never changes the code generated;
        # sim.py checks that .text is byte-identical to the product's.
        cfg.ccflags = cfg.ccflags + ["-gdwarf-4"]
        cfg.linkflags = cfg.linkflags + ["-gdwarf-4"]
    for p in extra:
        if not p.is_file():
            raise BuildError(f"{p}: no such source file")
    key = input_hash(inputs, cfg, list(extra))
    final = cache_root() / key
    report_file = final / "report.json"
    if use_cache and report_file.is_file():
        return json.loads(report_file.read_text())
    cache_root().mkdir(parents=True, exist_ok=True)
    # One builder per key at a time (parallel test workers share the cache):
    # the others wait and find its result.
    import fcntl
    with open(cache_root() / f".lock-{key}", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if use_cache and report_file.is_file():
            return json.loads(report_file.read_text())
        return _build_into(inputs, cfg, key, final, report_file, jobs, extra)


def _build_into(inputs, cfg, key, final, report_file, jobs, extra) -> dict:
    tmp = Path(tempfile.mkdtemp(prefix=f".{key}-", dir=cache_root()))
    try:
        objects = cache_root() / "framework" / framework_hash(inputs, cfg)
        ours = cache_root() / "ours" / (input_hash(inputs, cfg, []) if extra else key)
        report = Builder(inputs, cfg, tmp, jobs or os.cpu_count() or 1, list(extra), objects, ours).build()
        report["key"] = key
        report["elf"] = str(final / "firmware.elf")
        (tmp / "report.json").write_text(json.dumps(report, indent=1, sort_keys=True) + "\n")
        if final.exists():  # another process finished the same build first
            shutil.rmtree(tmp)
        else:
            try:
                os.rename(tmp, final)
            except OSError:
                shutil.rmtree(tmp, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return json.loads(report_file.read_text())


STACK_SPARE_MIN = 1024  # bytes the stack bound must leave unused


def size_line(r: dict) -> str:
    return (f"ATmega4809: flash {r['flash']} / {r['flash_max']} B, RAM {r['ram']} / {r['ram_max']} B "
            f"({r['compiler']})")


def stack_line(r: dict) -> str:
    s = r["stack"]
    if "error" in s:
        return f"stack: no bound ({s['error']})"
    return (f"stack: {s['total_bytes']} B at most (main {s['main_bytes']} + interrupts {s['isr_bytes']}) "
            f"of {s['free_ram']} B free RAM, {s['spare_bytes']} B spare")


FLASH_FIGURES = "firmware/avr4809_flash.json"


def record_flash_figures(report: dict) -> None:
    """Keep the build's flash figures beside the project (outside the
    folders the input hash reads), for w2r-codegen to refuse a spec whose
    tables would not fit: rewritten only when they change."""
    g = report.get("gait_flash") or {}
    if not g.get("guard_bytes") or g.get("transitions_bytes") is None:
        return
    # each guard's C body beside its bytes: w2r-codegen fits bytes to the
    # body's comparisons and prices a new spec's guards with that fit
    tables = (ROOT / "firmware" / "src" / "generated" / "w2r_tables.cpp").read_text()
    bodies = dict((int(m.group(1)), m.group(2)) for m in
                  re.finditer(r"bool guard_(\d+)\(const Signals& s\) \{ return (.*); \}", tables))
    if sorted(bodies) != list(range(len(g["guard_bytes"]))):
        return
    text = json.dumps({"about": "written by firmware/avr4809/build.py from its last build of the project's "
                                "generated tables; read by w2r-codegen for the flash budget",
                       "flash": report["flash"], "flash_max": report["flash_max"],
                       "transitions_bytes": g["transitions_bytes"],
                       "guards": [{"bytes": n, "body": bodies[i]} for i, n in enumerate(g["guard_bytes"])]},
                      indent=1) + "\n"
    path = ROOT / FLASH_FIGURES
    try:
        if path.is_file() and path.read_text() == text:
            return
        tmp = path.with_name(path.name + f".{os.getpid()}.tmp")
        tmp.write_text(text)
        os.replace(tmp, path)
    except OSError as e:
        print(f"avr4809: {path}: {e.strerror}; the flash figures were not recorded", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", action="store_true", help="print the whole report as JSON")
    ap.add_argument("--no-cache", action="store_true", help="build even when the cache has this tree (the framework's objects, keyed by their own inputs, are still reused)")
    ap.add_argument("-j", "--jobs", type=int, help="parallel compiles (default: the machine's cores)")
    ap.add_argument("--root", type=Path, help="the project to build (default: this checkout)")
    ap.add_argument("--extra-source", type=Path, action="append", default=[], metavar="FILE",
                    help="compile and link FILE as one more of our sources (link probes)")
    ap.add_argument("--debug-info", action="store_true",
                    help="add -g (DWARF only, the same code) for the simulator's per-section cycle count")
    args = ap.parse_args(argv)
    global ROOT
    if args.root:
        ROOT = args.root.resolve()
        if not (ROOT / "platformio.ini").is_file():
            print(f"avr4809: {ROOT}: no platformio.ini (not a walk2roll project)", file=sys.stderr)
            return 1
    try:
        report = build(args.jobs, use_cache=not args.no_cache, extra=[p.resolve() for p in args.extra_source],
                       debug_info=args.debug_info)
    except BuildError as e:
        print(f"avr4809: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("avr4809: interrupted", file=sys.stderr)
        return 130
    if not args.extra_source and not args.debug_info:
        record_flash_figures(report)
    if args.json:
        print(json.dumps(report, indent=1, sort_keys=True))
    else:
        print(size_line(report))
        print(stack_line(report))
        print("vectors: " + ", ".join(f"{n} {name}" for n, name in report["vectors"].items()))
        print(f"  {report['elf']}  [device files: {report['device_files']}]")
    over = [what for what, n, limit in (("flash", report["flash"], report["flash_max"]),
                                        ("RAM", report["ram"], report["ram_max"])) if n > limit]
    spare = report["stack"].get("spare_bytes")
    if spare is None or spare < STACK_SPARE_MIN:
        over.append(f"stack (needs {STACK_SPARE_MIN} B spare)")
    if over:
        print(f"avr4809: the firmware does not fit the ATmega4809 ({' and '.join(over)} over the limit)",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
