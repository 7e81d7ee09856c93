"""The one runner of the studies that run the twin many times
(`w2r-design tune`, `w2r-design search --simulate-top`, `w2r-hil run
--physics --ensemble`): the same calls in this process (one worker) or on a
Dask distributed cluster (a LocalCluster of single-threaded processes on
loopback, or an existing scheduler), results in the order of the calls, so
a study's output depends on its seed and never on the worker count. A call
lost with a worker is rerun by Dask; Ctrl-C closes the cluster whole before
it is raised.
"""
from __future__ import annotations

import os
import shutil
import tempfile

from w2r.codegen.design.spec import UserError


class StudyError(UserError):
    """A user error: one sentence, exit 2, nothing written."""


def make(fn, workers=None, scheduler=None):
    """The runner for --workers / --scheduler: in this process for one
    local worker, else Dask (workers default: this machine's cores)."""
    if workers is not None and workers < 1:
        raise StudyError(f"--workers {workers}: at least one worker")
    if scheduler:
        check_scheduler(scheduler)
        return DaskRunner(fn, workers, scheduler)
    workers = workers or (os.cpu_count() or 1)
    return LocalRunner(fn) if workers == 1 else DaskRunner(fn, workers)


class LocalRunner:
    """Calls of fn one after the other in this process (one worker)."""
    workers = 1

    def __init__(self, fn):
        self.fn = fn

    def map(self, calls):
        return [self.fn(*c) for c in calls]

    def close(self):
        pass


def dask_setup(worker):
    """Dask's preload hook, in each worker of the tune's own LocalCluster."""
    import signal
    signal.signal(signal.SIGINT, signal.SIG_IGN)


# Dask's Client retries a refused connection until its timeout (10 s and
# more). A scheduler that is up answers a TCP connect at once, so a plain
# connect decides "unreachable" in this long at most; the Dask handshake
# that follows keeps the 10 s it always had (a loaded remote scheduler).
SCHEDULER_TIMEOUT_S = 3.0


def check_scheduler(address: str) -> None:
    """A StudyError naming the address unless a TCP connection to the Dask
    scheduler at `address` (tcp://HOST:PORT, tls://..., HOST:PORT) opens.
    Other transports (inproc, ucx) are left to Dask."""
    import socket

    from distributed.comm.addressing import parse_address, parse_host_port
    what = f"--scheduler {address}: cannot reach the Dask scheduler"
    try:
        scheme, loc = parse_address(address)
        if scheme not in ("tcp", "tls"):
            return
        host, port = parse_host_port(loc)
    except (ValueError, TypeError):
        raise StudyError(f"--scheduler {address}: not a Dask scheduler address (use tcp://HOST:PORT)") from None
    try:
        with socket.create_connection((host, port), timeout=SCHEDULER_TIMEOUT_S):
            pass
    except socket.timeout:
        raise StudyError(f"{what} (no answer in {SCHEDULER_TIMEOUT_S:g} s)") from None
    except OSError as e:
        raise StudyError(f"{what} ({e.strerror or e})") from None


class DaskRunner:
    """Calls of fn on a Dask distributed cluster: a LocalCluster of
    `workers` single-threaded processes on loopback, or the scheduler at
    `address`. fn must be importable by name on the workers (a module's
    function)."""

    def __init__(self, fn, workers=None, address=None):
        self.fn = fn
        import logging
        import warnings

        import dask
        from distributed import Client, LocalCluster
        logging.getLogger("distributed").setLevel(logging.ERROR)
        # a gather cut short by Ctrl-C leaves its task's AllExit unretrieved
        logging.getLogger("asyncio").setLevel(logging.CRITICAL)
        # another cluster on this machine holds the default HTTP port
        warnings.filterwarnings("ignore", message="Port .* is already in use")
        self.cluster = None
        self.scratch = None
        if address:
            check_scheduler(address)
            try:
                self.client = Client(address, timeout="10s")
            except (OSError, TimeoutError) as e:
                raise StudyError(f"--scheduler {address}: cannot reach the Dask scheduler ({e})") from None
            except Exception as e:
                # something listens there but does not speak Dask's protocol
                # (garbage frame lengths end as a MemoryError, ...)
                raise StudyError(f"--scheduler {address}: what answers there is not a Dask scheduler "
                                f"({type(e).__name__})") from None
            info = self.client.scheduler_info()
            self.workers = max(1, sum(w.get("nthreads", 1) for w in info["workers"].values()))
        else:
            # Ctrl-C is this process's to handle (it closes the cluster and
            # says one line): the workers ignore SIGINT (dask_setup below,
            # run by every worker this cluster starts, restarts included).
            # The cluster's scratch folders, gone with it: Dask's default
            # (dask-scratch-space in the temporary folder) stays behind.
            self.scratch = tempfile.mkdtemp(prefix="w2r-dask-")
            self._old_tmp = dask.config.get("temporary-directory", None)
            dask.config.set({"temporary-directory": self.scratch})
            self.cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                        host="127.0.0.1", dashboard_address=None, silence_logs=logging.CRITICAL,
                                        preload=["w2r.hil.studies.runner"])
            self.client = Client(self.cluster)
            self.workers = workers

    def map(self, calls):
        # pure=False: a rerun of the same values is a new task; retries
        # cover a worker lost mid-trial (Dask reschedules its tasks too).
        futs = [self.client.submit(self.fn, *c, pure=False, retries=3) for c in calls]
        try:
            return self.client.gather(futs)
        except BaseException:
            self.client.cancel(futs)
            raise

    def close(self):
        """Shut the client and the cluster down whole, even on Ctrl-C: one
        that lands here waits for the close to finish and is raised after
        it. Cut short, the close was left to distributed's atexit hook,
        which waited up to 10 s for the half-closed cluster."""
        import signal
        got = []
        try:
            old = signal.signal(signal.SIGINT, lambda *_: got.append(True))
        except ValueError:          # not the main thread: nothing to hold
            old = None
        try:
            self.client.close()
            if self.cluster is not None:
                try:
                    self.cluster.close()
                except TimeoutError:
                    # On a loaded machine a worker can take longer than the
                    # nanny's 5 s to exit after its kill (seen twice with 2
                    # niced workers at load 6): the kill was sent, only the
                    # wait ran out, and no process was left. Raised, it threw
                    # away a finished 200-trial tune before tuned.yaml.
                    pass
        finally:
            if old is not None:
                signal.signal(signal.SIGINT, old)
            if self.scratch is not None:
                import dask
                dask.config.set({"temporary-directory": self._old_tmp})
                shutil.rmtree(self.scratch, ignore_errors=True)
        if got:
            raise KeyboardInterrupt
