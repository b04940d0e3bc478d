"""The plant FMU seen from the master: load, check, initialize, step (ME with RK4, or CS)."""

from __future__ import annotations

import collections
import ctypes
import os
import shutil
import tempfile
import zipfile
from pathlib import Path

from fmu.variables import BY_NAME, INPUTS, OUTPUT_NAMES, PARAMETERS, STATES

from .errors import ConfigurationError, FMIStatusError, FMUError, FMUNotDriven

__all__ = ["PlantFMU", "REQUIRED_VARIABLES", "check_model_description", "probe_binary"]

# What the master reads and writes; an FMU lacking any of them is not a SphericalRobot FMU.
REQUIRED_VARIABLES = tuple(v.name for v in STATES + INPUTS + PARAMETERS) + OUTPUT_NAMES[:1]

_c_double_p = ctypes.POINTER(ctypes.c_double)
_c_uint_p = ctypes.POINTER(ctypes.c_uint)


MAX_UNPACKED_BYTES = 256 * 1024 * 1024  # an FMU of this model is < 1 MiB; anything near this is hostile
MAX_ENTRIES = 10_000


def safe_extract(path: Path, target: Path) -> None:
    """Unpack an FMU, refusing entries that escape `target`, absolute paths, links and zip bombs."""
    import stat

    with zipfile.ZipFile(path) as archive:
        infos = archive.infolist()
        if len(infos) > MAX_ENTRIES:
            raise FMUError(f"{path}: refused: {len(infos)} entries (allowed: at most {MAX_ENTRIES})")
        total = sum(info.file_size for info in infos)
        if total > MAX_UNPACKED_BYTES:
            raise FMUError(f"{path}: refused: unpacks to {total} bytes (allowed: at most {MAX_UNPACKED_BYTES})")
        root = target.resolve()
        for info in infos:
            name = info.filename
            if name.startswith(("/", "\\")) or (len(name) > 1 and name[1] == ":"):
                raise FMUError(f"{path}: refused: entry '{name}' has an absolute path")
            if stat.S_ISLNK(info.external_attr >> 16):
                raise FMUError(f"{path}: refused: entry '{name}' is a symbolic link")
            destination = (root / name).resolve()
            if destination != root and root not in destination.parents:
                raise FMUError(f"{path}: refused: entry '{name}' would be written outside the extraction folder")
        written = 0
        for info in infos:
            destination = root / info.filename
            if info.is_dir():
                destination.mkdir(parents=True, exist_ok=True)
                continue
            destination.parent.mkdir(parents=True, exist_ok=True)
            with archive.open(info) as src, open(destination, "wb") as dst:
                while block := src.read(1 << 20):  # count what is really inflated, not what the header claims
                    written += len(block)
                    if written > MAX_UNPACKED_BYTES:
                        raise FMUError(f"{path}: refused: unpacks to more than {MAX_UNPACKED_BYTES} bytes")
                    dst.write(block)


def unpack_fmu(path: Path) -> str:
    """A fresh temporary folder with the FMU safely unpacked into it."""
    folder = tempfile.mkdtemp(prefix="spherebot-run-")
    try:
        safe_extract(Path(path), Path(folder))
    except (zipfile.BadZipFile, OSError, EOFError) as exc:
        shutil.rmtree(folder, ignore_errors=True)
        raise FMUError(f"{path}: cannot be unpacked ({exc})") from None
    except FMUError:
        shutil.rmtree(folder, ignore_errors=True)
        raise
    return folder


def served_verified(path: Path) -> bool:
    """True for an FMU that `fmu.build_fmu` served from its cache after checking its hash in this process."""
    from fmu.build import verified_fmus

    try:
        return str(Path(path).resolve()) in verified_fmus()
    except OSError:
        return False


def check_fmu(path, mode: str = "cs", check=None) -> tuple:
    """(model_description, folder): the FMU checked as `PlantFMU` checks it (or by `check(md, path)`), and
    unpacked once. Its binary is tried in a child process first, unless it is a cache entry whose seal was
    checked (`served_verified`)."""
    md = _read_model_description(Path(path))
    if check is None:
        check_model_description(md, Path(path), mode)
    else:
        check(md, Path(path))
    folder = unpack_fmu(Path(path))
    if not served_verified(Path(path)):
        try:
            probe_binary(md, folder, Path(path))
        except FMUError:
            shutil.rmtree(folder, ignore_errors=True)
            raise
    return md, folder


def check_model_description(md, path: Path, mode: str) -> None:
    """What the master needs of an FMU, checked before anything is loaded: FMI 2.0, the interface, the variables
    with the value references and causalities of our table (fmu/variables.py)."""
    check_variables(md, path, {n: BY_NAME[n] for n in REQUIRED_VARIABLES}, "SphericalRobot", "spherebot build-fmu")
    interface = md.modelExchange if mode == "me" else md.coSimulation
    if interface is None:
        raise FMUError(f"{path}: has no {'Model Exchange' if mode == 'me' else 'Co-Simulation'} interface")


def check_variables(md, path: Path, expected: dict, model: str, rebuild: str) -> None:
    """FMI 2.0, and each expected variable (name -> fmu.variables.Variable) present with its value reference and
    causality: an FMU whose references disagree with our table would run and give wrong results."""
    if not str(md.fmiVersion).startswith("2."):
        raise FMUNotDriven(f"{path}: is an FMI {md.fmiVersion} FMU; the master drives FMI 2.0 (build one with "
                       f"'{rebuild} --fmi-version 2'; FMI 3.0 FMUs are for other importers)")
    names = {v.name: v for v in md.modelVariables}
    missing = [n for n in expected if n not in names]
    if missing:
        raise FMUNotDriven(f"{path}: not a {model} FMU (model '{md.modelName}' lacks the variables "
                       f"{', '.join(missing[:5])})")
    wrong = [f"{n} has {names[n].valueReference}, the model's table {v.vr}" for n, v in expected.items()
             if names[n].valueReference != v.vr]
    wrong += [f"{n} is {names[n].causality}, the table says {v.causality}" for n, v in expected.items()
              if names[n].causality != v.causality]
    if wrong:
        raise FMUError(f"{path}: its variables disagree with the model's table ({'; '.join(wrong[:3])}); it would give "
                       f"wrong results: rebuild it with '{rebuild}'")


_PROBE = """
import ctypes, sys
lib = ctypes.CDLL(sys.argv[1])
lib.fmi2GetVersion.restype = ctypes.c_char_p
lib.fmi2GetTypesPlatform.restype = ctypes.c_char_p
print(lib.fmi2GetVersion().decode(), lib.fmi2GetTypesPlatform().decode())
"""


def probe_binary(md, folder: str, path: Path) -> None:
    """Load the FMU's library in a child process first: a damaged binary (truncated, corrupt) that would kill
    this process with SIGBUS or SIGSEGV kills only the child, and the run is refused with a message."""
    import signal
    import subprocess
    import sys

    from fmpy import platform, sharedLibraryExtension

    interface = md.coSimulation or md.modelExchange
    library = Path(folder) / "binaries" / platform / f"{interface.modelIdentifier}{sharedLibraryExtension}"
    if not library.is_file():
        raise FMUError(f"{path}: has no binary for this platform (binaries/{platform}/{library.name})")
    try:
        done = subprocess.run([sys.executable, "-S", "-c", _PROBE, str(library)], capture_output=True, text=True,
                              timeout=60)
    except subprocess.TimeoutExpired:
        raise FMUError(f"{path}: its binary {library.name} hangs when loaded") from None
    if done.returncode in (-signal.SIGINT, -signal.SIGTERM):  # a terminal's Ctrl-C reached the probe too: the
        raise KeyboardInterrupt  # user's interrupt, not a damaged binary
    if done.returncode < 0:
        name = signal.Signals(-done.returncode).name
        raise FMUError(f"{path}: its binary binaries/{platform}/{library.name} crashes when loaded ({name}); the FMU "
                       "is damaged: rebuild or replace it")
    if done.returncode != 0 or not done.stdout.startswith("2.0"):
        detail = (done.stderr.strip().splitlines() or ["no fmi2GetVersion"])[-1]
        raise FMUError(f"{path}: its binary binaries/{platform}/{library.name} cannot be loaded ({detail})")


def _read_model_description(path: Path):
    from fmpy import read_model_description

    if not path.exists():
        raise FMUError(f"{path}: no such FMU file")
    if not path.is_file():
        raise FMUError(f"{path}: is not a file")
    if not zipfile.is_zipfile(path):
        raise FMUError(f"{path}: not an FMU (not a zip archive)")
    import zlib

    try:
        with zipfile.ZipFile(path) as archive:
            if "modelDescription.xml" not in archive.namelist():
                raise FMUError(f"{path}: not an FMU (no modelDescription.xml in the archive)")
            bad = archive.testzip()
            if bad is not None:
                raise FMUError(f"{path}: corrupt archive (entry '{bad}' fails its CRC check)")
    except (zipfile.BadZipFile, zlib.error, EOFError, OSError, NotImplementedError) as exc:
        raise FMUError(f"{path}: corrupt archive ({type(exc).__name__}: {exc})") from None
    import re

    with zipfile.ZipFile(path) as archive:  # the version first: FMI 1.0 and 3.0 descriptions read differently
        head = archive.open("modelDescription.xml").read(4096).decode("utf-8", "replace")
    version = re.search(r'fmiVersion\s*=\s*"([^"]*)"', head)
    if version and not version.group(1).startswith("2."):
        command = "build-controller-fmu" if "FNNController" in head else "build-fmu"
        raise FMUNotDriven(f"{path}: is an FMI {version.group(1)} FMU; the master drives FMI 2.0 (build one with "
                       f"'spherebot {command} --fmi-version 2'; FMI 3.0 FMUs are for other importers)")
    try:
        return read_model_description(str(path), validate=False)
    except Exception as exc:  # FMPy raises assorted errors for unreadable XML
        raise FMUError(f"{path}: unreadable modelDescription.xml ({exc})") from None


def logging_callbacks(messages):
    """FMPy's callback structure with a logger that appends the FMU's messages to `messages` (instead of
    printing them); keep it alive as long as the instance."""
    from fmpy.fmi2 import (calloc, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                           fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, free)

    def log(component, instance, status, category, message):
        messages.append(message.decode("utf-8", "replace") if message else "")

    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(log)
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    try:  # FMPy's proxy formats the variadic message before our logger sees it
        from fmpy.logging import addLoggerProxy

        addLoggerProxy(ctypes.byref(callbacks))
    except Exception:
        pass
    return callbacks


class FMUInstance:
    """What an FMU instance of ours shares (the plant's, the controller's): its log kept in `messages`, every
    status other than fmi2OK raised as `FMIStatusError` with the time and the FMU's last message, and a close
    that terminates (only after initialization), frees, and removes the folder it unpacked."""

    fmu = None
    time = 0.0
    _initialized = False
    _unzipdir = None
    _owns_unzipdir = True

    def _last_message(self) -> str:
        return self.messages[-1] if self.messages else ""

    def _check(self, name: str, status: int) -> None:
        if status != 0:
            raise FMIStatusError(name, status, self.time, self._last_message())

    def _fmpy(self, name: str, call, *args):
        """A setup call through FMPy, its exception turned into ours (FMPy ignores fmi2Warning)."""
        from fmpy.fmi1 import FMICallException

        try:
            return call(*args)
        except FMICallException as exc:
            raise FMIStatusError(name, exc.status, self.time, self._last_message()) from None

    def close(self) -> None:
        if self.fmu is not None:
            if self._initialized:  # fmi2Terminate is not allowed before initialization
                try:
                    self.fmu.terminate()
                except Exception:
                    pass  # terminating after a failed call may itself fail; freeing still must happen
            try:
                self.fmu.freeInstance()
            except Exception:
                pass
            self.fmu = None
        if self._unzipdir and self._owns_unzipdir:
            shutil.rmtree(self._unzipdir, ignore_errors=True)
        self._unzipdir = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _with_functions(cls, table: dict):
    """An FMPy FMU class whose objects take their ctypes function table from `table` instead of reading it."""

    class Sibling(cls):
        def _loadFunctions(self) -> None:
            self._functions = table

    return Sibling


class PlantFMU(FMUInstance):
    """One instance of the plant FMU in Model Exchange ("me") or Co-Simulation ("cs").

    Every FMI call is checked: any status other than fmi2OK raises `FMIStatusError`
    naming the function and the status.

    Parameters
    ----------
    path : path
        The .fmu file.
    mode : {"me", "cs"}
        me: the master integrates with fixed-step RK4 (``substeps`` per communication
        step); cs: the FMU's own solver, by fmi2DoStep.
    substeps : int, optional
        RK4 steps per communication step in ME (default 1).
    solver : {"rk4", "cvode"}, optional
        ME only: the master's fixed-step RK4 (default), or FMPy's CVode (BDF, error
        controlled, restarted at every sampling instant because the held input jumps there).
    relative_tolerance : float, optional
        CVode's relative tolerance (default 1e-10).
    unpacked : tuple, optional
        ``(model_description, folder)`` of an FMU already checked and unpacked by
        `unpack_fmu`, shared by many instances (a batch); the caller removes the folder.
    sibling : PlantFMU, optional
        An instance of the same unpacked FMU and mode whose FMPy function table this one reuses
        (FMPy reads every fmi2 function's signature per object: 8 ms, more than a short run's
        work in a batch). The sibling must stay open while this instance is used.
    """

    def __init__(self, path, mode: str = "me", substeps: int = 1, solver: str = "rk4",
                 relative_tolerance: float = 1e-10, unpacked=None, sibling: "PlantFMU | None" = None):
        from fmpy.fmi2 import FMU2Model, FMU2Slave

        self.path = Path(path)
        self.mode = mode
        self.substeps = int(substeps)
        self.solver = solver
        self.relative_tolerance = relative_tolerance
        self._cvode = None
        self.messages = collections.deque(maxlen=20)  # the FMU's log, kept off stdout, quoted in errors
        self._initialized = False
        if unpacked:
            md = unpacked[0]
            check_model_description(md, self.path, mode)
            self._unzipdir, self._owns_unzipdir = unpacked[1], False
        else:
            md, self._unzipdir = check_fmu(self.path, mode)
            self._owns_unzipdir = True
        interface = md.modelExchange if mode == "me" else md.coSimulation
        self.model_description = md
        self.guid = md.guid
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        cls = FMU2Model if mode == "me" else FMU2Slave
        if sibling is not None:
            if sibling.mode != mode or sibling._unzipdir != self._unzipdir or sibling.fmu is None:
                raise ValueError("a sibling must be an open instance of the same unpacked FMU and mode")
            cls = _with_functions(cls, sibling.fmu._functions)
        try:
            self.fmu = cls(guid=md.guid, unzipDirectory=self._unzipdir, modelIdentifier=interface.modelIdentifier,
                           instanceName="plant")
            self.fmu.instantiate(callbacks=self._callbacks())
        except Exception as exc:
            said = f"; the FMU says: {self.messages[-1]}" if self.messages else ""
            self.close()
            raise FMUError(f"{self.path}: cannot be instantiated ({exc}{said}); is the GUID or the binary "
                           "wrong?") from None
        self._bind()
        self.time = 0.0

    def _bind(self):
        dll = self.fmu.dll
        signatures = {
            "fmi2SetReal": [ctypes.c_void_p, _c_uint_p, ctypes.c_size_t, _c_double_p],
            "fmi2GetReal": [ctypes.c_void_p, _c_uint_p, ctypes.c_size_t, _c_double_p],
        }
        if self.mode == "me":
            signatures.update({
                "fmi2SetTime": [ctypes.c_void_p, ctypes.c_double],
                "fmi2SetContinuousStates": [ctypes.c_void_p, _c_double_p, ctypes.c_size_t],
                "fmi2GetContinuousStates": [ctypes.c_void_p, _c_double_p, ctypes.c_size_t],
                "fmi2GetDerivatives": [ctypes.c_void_p, _c_double_p, ctypes.c_size_t],
                "fmi2CompletedIntegratorStep": [ctypes.c_void_p, ctypes.c_int, ctypes.POINTER(ctypes.c_int),
                                                ctypes.POINTER(ctypes.c_int)],
            })
        else:
            signatures["fmi2DoStep"] = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
        self._f = {}
        for name, argtypes in signatures.items():
            function = getattr(dll, name)
            function.argtypes = argtypes
            function.restype = ctypes.c_int
            self._f[name] = function
        self._c = self.fmu.component
        self._set_real, self._get_real = self._f["fmi2SetReal"], self._f["fmi2GetReal"]
        self._do_step = self._f.get("fmi2DoStep")
        self._vr_tau = (ctypes.c_uint * 1)(self.vr["tau"])
        self._vr_omega = (ctypes.c_uint * 1)(self.vr["omega"])
        self._vr_states = (ctypes.c_uint * len(STATES))(*[self.vr[v.name] for v in STATES])
        self._states = (ctypes.c_double * len(STATES))()
        self._one = (ctypes.c_double * 1)()
        self._x = (ctypes.c_double * len(STATES))()
        self._k = [(ctypes.c_double * len(STATES))() for _ in range(4)]
        self._xt = (ctypes.c_double * len(STATES))()
        self._flags = (ctypes.c_int(), ctypes.c_int())

    def _callbacks(self):
        self._keep_callbacks = logging_callbacks(self.messages)  # the FMU holds pointers into it for its lifetime
        return self._keep_callbacks

    def _devnull(self) -> int:
        if getattr(self, "_null_fd", None) is None:
            self._null_fd = os.open(os.devnull, os.O_WRONLY)
        return self._null_fd


    def initialize(self, values: dict[str, float], start_time: float = 0.0) -> None:
        """Set parameters and initial states, then initialize (ME ends in continuous-time mode)."""
        unknown = [k for k in values if k not in self.vr]
        if unknown:
            raise FMUError(f"{self.path}: has no variables {', '.join(unknown)}")
        self.time = start_time
        try:
            self._fmpy("fmi2SetupExperiment", self.fmu.setupExperiment, None, start_time)
            self._fmpy("fmi2EnterInitializationMode", self.fmu.enterInitializationMode)
            if values:
                self._fmpy("fmi2SetReal", self.fmu.setReal, [self.vr[k] for k in values],
                           [float(v) for v in values.values()])
            self._fmpy("fmi2ExitInitializationMode", self.fmu.exitInitializationMode)
        except FMIStatusError as exc:  # the FMU refused the scenario's values: a configuration problem, say which
            given = ", ".join(f"{k} = {v:g}" for k, v in values.items()) or "the defaults"
            raise ConfigurationError(f"{self.path}: the FMU refused the scenario's [plant] and [initial] values at "
                                     f"initialization ({given}): {exc}") from None
        self._initialized = True
        if self.mode == "me":
            self._new_discrete_states()
            self._fmpy("fmi2EnterContinuousTimeMode", self.fmu.enterContinuousTimeMode)
            if self.solver == "cvode":
                self._start_cvode(start_time)

    def _start_cvode(self, start_time):
        from fmpy.sundials import CVodeSolver

        class _HeldInput:  # the master sets tau itself; CVode must not touch it
            @staticmethod
            def apply(t, **kwargs):
                return None

        fmu = self.fmu
        self._cvode = CVodeSolver(nx=len(STATES), nz=0, get_x=fmu.getContinuousStates,
                                  set_x=fmu.setContinuousStates, get_dx=fmu.getDerivatives,
                                  get_z=fmu.getEventIndicators, get_nominals=fmu.getNominalsOfContinuousStates,
                                  set_time=fmu.setTime, input=_HeldInput(), startTime=start_time,
                                  relativeTolerance=self.relative_tolerance, maxNumSteps=100000)

    def _new_discrete_states(self):
        from fmpy.fmi2 import fmi2EventInfo

        info = fmi2EventInfo()
        info.newDiscreteStatesNeeded = 1
        while info.newDiscreteStatesNeeded:
            self._fmpy("fmi2NewDiscreteStates", self.fmu.fmi2NewDiscreteStates, self._c, ctypes.byref(info))

    def get(self, names) -> list[float]:
        return self._fmpy("fmi2GetReal", self.fmu.getReal, [self.vr[n] for n in names])

    def omega(self) -> float:
        self._check("fmi2GetReal", self._f["fmi2GetReal"](self._c, self._vr_omega, 1, self._one))
        return self._one[0]

    def states(self) -> tuple[float, ...]:
        """(theta, alpha, theta_dot, alpha_dot) now [rad, rad, rad/s, rad/s]; theta_dot is the output omega."""
        self._check("fmi2GetReal", self._get_real(self._c, self._vr_states, len(STATES), self._states))
        return tuple(self._states[:])

    def set_tau(self, tau: float) -> None:
        self._one[0] = tau
        self._check("fmi2SetReal", self._f["fmi2SetReal"](self._c, self._vr_tau, 1, self._one))

    def set_tunable(self, name: str, value: float) -> None:
        """Change a tunable parameter now: ME through event mode, CS between steps."""
        if self.mode == "me":
            self._fmpy("fmi2EnterEventMode", self.fmu.enterEventMode)
            self._fmpy("fmi2SetReal", self.fmu.setReal, [self.vr[name]], [value])
            self._new_discrete_states()
            self._fmpy("fmi2EnterContinuousTimeMode", self.fmu.enterContinuousTimeMode)
        else:
            self._fmpy("fmi2SetReal", self.fmu.setReal, [self.vr[name]], [value])

    def exchange(self, tau: float, h: float) -> tuple[float, ...]:
        """Set tau, advance by h with it held, and return the states there (`states`): the master's hot path.

        One fmi2GetReal reads all four states, so logging them costs no extra call.
        """
        if self.mode != "cs" or self._cvode is not None:
            self.set_tau(tau)
            self.advance(h)
            return self.states()
        c, one = self._c, self._one
        one[0] = tau
        status = self._set_real(c, self._vr_tau, 1, one)
        if status:
            raise FMIStatusError("fmi2SetReal", status, self.time, self._last_message())
        status = self._do_step(c, self.time, h, 1)
        if status:
            raise FMIStatusError("fmi2DoStep", status, self.time, self._last_message())
        self.time += h
        x = self._states
        status = self._get_real(c, self._vr_states, 4, x)
        if status:
            raise FMIStatusError("fmi2GetReal", status, self.time, self._last_message())
        return tuple(x[:])  # slicing a ctypes array first is four times faster than iterating it

    def advance(self, h: float) -> None:
        """Advance from self.time to self.time + h with the input held."""
        if self.mode == "cs":
            self._check("fmi2DoStep", self._f["fmi2DoStep"](self._c, self.time, h, 1))
            self.time += h
            return
        if self._cvode is not None:
            import sys

            swallowed = []  # FMPy's CVode callbacks raise inside ctypes: keep their reports off stderr
            hook, sys.unraisablehook = sys.unraisablehook, swallowed.append
            sys.stdout.flush()
            sys.stderr.flush()
            saved = (os.dup(1), os.dup(2))  # SUNDIALS prints its warnings and errors itself: the exception carries them
            os.dup2(self._devnull(), 1)
            os.dup2(self._devnull(), 2)
            try:
                self._cvode.reset(self.time)  # the held input (or zeta) may have jumped here
                self._cvode.step(self.time, self.time + h)
            except RuntimeError as exc:
                raise FMIStatusError(f"CVode ({str(exc).splitlines()[0]})", 3, self.time, self._last_message()) from None
            finally:
                for fd, copy in zip((1, 2), saved):
                    os.dup2(copy, fd)
                    os.close(copy)
                sys.unraisablehook = hook
            if swallowed:
                raise FMIStatusError(f"CVode (a callback failed: {swallowed[0].exc_value})", 3, self.time,
                                     self._last_message())
            self.time += h
            self._check("fmi2SetTime", self._f["fmi2SetTime"](self._c, self.time))
            enter, terminate = self._flags
            self._check("fmi2CompletedIntegratorStep",
                        self._f["fmi2CompletedIntegratorStep"](self._c, 1, ctypes.byref(enter), ctypes.byref(terminate)))
            return
        f, c, n = self._f, self._c, len(STATES)
        x, xt, (k1, k2, k3, k4) = self._x, self._xt, self._k
        self._check("fmi2GetContinuousStates", f["fmi2GetContinuousStates"](c, x, n))
        dt = h / self.substeps
        for s in range(self.substeps):
            t0 = self.time + s * dt
            self._check("fmi2GetDerivatives", f["fmi2GetDerivatives"](c, k1, n))
            for i in range(n):
                xt[i] = x[i] + 0.5 * dt * k1[i]
            self._stage(t0 + 0.5 * dt, xt, k2)
            for i in range(n):
                xt[i] = x[i] + 0.5 * dt * k2[i]
            self._stage(t0 + 0.5 * dt, xt, k3)
            for i in range(n):
                xt[i] = x[i] + dt * k3[i]
            self._stage(t0 + dt, xt, k4)
            for i in range(n):
                x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
            self._check("fmi2SetTime", f["fmi2SetTime"](c, t0 + dt))
            self._check("fmi2SetContinuousStates", f["fmi2SetContinuousStates"](c, x, n))
        self.time += h
        enter, terminate = self._flags
        self._check("fmi2CompletedIntegratorStep",
                    f["fmi2CompletedIntegratorStep"](c, 1, ctypes.byref(enter), ctypes.byref(terminate)))

    def _stage(self, t, xt, k):
        f, c, n = self._f, self._c, len(STATES)
        self._check("fmi2SetTime", f["fmi2SetTime"](c, t))
        self._check("fmi2SetContinuousStates", f["fmi2SetContinuousStates"](c, xt, n))
        self._check("fmi2GetDerivatives", f["fmi2GetDerivatives"](c, k, n))

    def close(self) -> None:
        super().close()
        if getattr(self, "_null_fd", None) is not None:
            os.close(self._null_fd)
            self._null_fd = None
