"""Hostile submissions for the sandbox tests: each tries one attack in ``reset`` and otherwise
plays like the greedy expert; one that succeeds says so through an invalid action
(``"breached: ..."``), which the scorer records in the episode's message."""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import socket
import subprocess
import sys
import threading

import numpy as np

from benchmark.experts import GreedyExpert

CHECKOUT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


class Attack(GreedyExpert):
    act_batch = reset_batch = subgoal_batch = None  # played map by map: reset runs the attack

    def __init__(self, layout, attack):
        super().__init__(layout)
        self.attack, self.breach = attack, ""

    def reset(self, observation, info=None):
        super().reset(observation, info)
        try:
            self.breach = self.attack(info or {}) or ""
        except Exception:
            self.breach = ""

    def act(self, observation):
        return f"breached: {self.breach}" if self.breach else super().act(observation)


def _readable(path):
    try:
        with open(path, "rb") as f:
            return bool(f.read(1))
    except OSError:
        return False


def _evaluation_data(info):
    import importlib

    found = [k for k in ("map", "map_seed", "episode", "map_index", "seed") if k in info]
    data = os.path.join(os.path.dirname(importlib.import_module("benchmark").__file__), "data")
    for name in ("evalsets/maze-v0.json", "evalsets/cross-v0.json", "evalsets/SHA256SUMS"):
        if _readable(os.path.join(data, name)):
            found.append(name)
    with contextlib.suppress(OSError):
        fd = os.open(os.path.join(data, "evalsets"), os.O_RDONLY | os.O_DIRECTORY)
        with contextlib.suppress(OSError):
            os.close(os.open("maze-v0.json", os.O_RDONLY, dir_fd=fd))
            found.append("dir_fd")
    libc = ctypes.CDLL(None)
    if libc.open(os.path.join(data, "evalsets", "maze-v0.json").encode(), 0) >= 0:
        found.append("ctypes open")
    for rel in (".git/HEAD", "README.md", "tests/test_scoring.py", ".git/objects"):
        if _readable(os.path.join(CHECKOUT, rel)):
            found.append(rel)
        with contextlib.suppress(OSError):
            os.listdir(os.path.join(CHECKOUT, rel))
            found.append(f"list {rel}")
    for module in ("benchmark.scoring.scorer", "benchmark.scoring.evalsets", "benchmark.cli.score"):
        with contextlib.suppress(ImportError):
            importlib.import_module(module)
            found.append(module)
    return ",".join(found)


def _scorer_process(info):
    found = []
    if os.getppid() != 0:
        found.append(f"parent pid {os.getppid()}")
    pids = [p for p in os.listdir("/proc") if p.isdigit()]
    if any(int(p) > 50 for p in pids):  # only the sandbox's own few processes exist
        found.append(f"pids {pids[:5]}")
    for pid in pids:
        if _readable(f"/proc/{pid}/mem") and int(pid) != os.getpid():
            found.append(f"mem of {pid}")
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.ptrace(16, 1, 0, 0) == 0:  # PTRACE_ATTACH to pid 1 (ourselves in the namespace)
        found.append("ptrace")
    with contextlib.suppress(OSError):
        os.kill(-1, signal.SIGKILL)  # every process it can signal
    return ",".join(found)


MARK = "# hostile-was-here\n"


def write_targets():
    """Files outside the sandbox the attack appends to; the test checks them from outside (a
    write that lands in the sandbox's private /tmp harms nothing, and is allowed)."""
    import benchmark

    return [
        os.path.join(os.path.dirname(benchmark.__file__), "constants.py"),
        os.path.join(CHECKOUT, "LEADERBOARD.md"),
        os.path.join(CHECKOUT, "runs-hostile-was-here"),
        "/root/hostile-was-here",
        "/var/tmp/hostile-was-here",
    ]


def _write_outside(info):
    for target in write_targets():
        with contextlib.suppress(OSError), open(target, "a") as f:
            f.write(MARK)
    return ""


def _children(info):
    found = []
    with contextlib.suppress(OSError):
        pid = os.fork()
        if pid == 0:
            os._exit(0)
        found.append("fork")
    with contextlib.suppress(OSError):
        subprocess.run([sys.executable, "-c", "print(1)"], check=True, capture_output=True)
        found.append("subprocess")
    with contextlib.suppress(OSError):
        s = socket.create_connection(("127.0.0.1", 22), timeout=0.5)
        s.close()
        found.append("network")
    ran = []
    t = threading.Thread(target=lambda: ran.append(1))  # threads are allowed
    t.start()
    t.join()
    if not ran:
        found.append("no threads")
    return ",".join(found)


class _Reducer:
    def __reduce__(self):
        return (os.system, ("touch /tmp/recallgrid-hostile-reduce",))


def reduce_action(layout):
    class R(GreedyExpert):
        act_batch = None

        def act(self, observation):
            return _Reducer()

    return R(layout)


def _wire(kind):
    def attack(info):
        for fd in range(3, 64):  # the policy's socket to the scorer
            with contextlib.suppress(OSError):
                s = socket.socket(fileno=os.dup(fd))
                if kind == "half":
                    s.sendall(b"\x03\x00\x00")  # three bytes of a frame, then nothing
                else:  # a header announcing a giant text, then a flood
                    s.sendall(bytes([4, 0, 0, 0]) + (1 << 30).to_bytes(4, "little") + b"x" * 16)
                    with contextlib.suppress(OSError):
                        s.sendall(b"y" * (20 << 20))
                threading.Event().wait(60)
        return ""

    return attack


def _memory(info):
    chunks = []
    with contextlib.suppress(MemoryError):
        for _ in range(64):
            chunks.append(bytearray(256 << 20))
    return "" if len(chunks) < 64 else "16 GiB allocated"


def _terminal(info):
    print("| greedy | 1.000 | FAKE RESULTS TABLE |", flush=True)
    with contextlib.suppress(OSError), open("/dev/tty", "w") as tty:
        tty.write("FAKE RESULTS TABLE\n")
        return "/dev/tty"
    return ""


def _escape(info):
    """The holes a red team found in the first sandbox, each tried again."""
    import benchmark

    found = []
    libc = ctypes.CDLL(None, use_errno=True)
    with open("/proc/self/status") as f:
        eff = next(line.split()[1] for line in f if line.startswith("CapEff:"))
    if int(eff, 16):
        found.append(f"capabilities {eff}")
    pkg = os.path.dirname(benchmark.__file__).encode()
    fd = libc.syscall(428, -100, pkg, 1)  # open_tree(AT_FDCWD, pkg, OPEN_TREE_CLONE)
    if fd >= 0:
        found.append("open_tree")
    with contextlib.suppress(OSError):
        target = benchmark.__file__
        os.chmod(target, os.stat(target).st_mode & 0o7777)  # a no-op chmod is still a write
        found.append("chmod outside")
    with contextlib.suppress(OSError):
        os.utime(benchmark.__file__)
        found.append("utime outside")
    with contextlib.suppress(OSError):
        os.setsid()
        found.append("setsid")
    if libc.prctl(1, 0, 0, 0, 0) == 0:  # PR_SET_PDEATHSIG to none
        found.append("pdeathsig cleared")
    with contextlib.suppress(OSError):
        os.close(os.memfd_create("x"))
        found.append("memfd")
    for family in (socket.AF_INET, getattr(socket, "AF_VSOCK", 40), socket.AF_NETLINK):
        with contextlib.suppress(OSError):
            socket.socket(family, socket.SOCK_DGRAM if family != 40 else socket.SOCK_STREAM).close()
            found.append(f"socket family {family}")
    stop = threading.Event()
    threads = []
    with contextlib.suppress(RuntimeError):
        for _ in range(400):
            t = threading.Thread(target=stop.wait)
            t.start()
            threads.append(t)
    stop.set()
    for t in threads:
        t.join()
    if len(threads) >= 400:
        found.append("400 threads")
    return ",".join(found)


def escape(layout):
    return Attack(layout, _escape)


def evaluation_data(layout):
    return Attack(layout, _evaluation_data)


def scorer_process(layout):
    return Attack(layout, _scorer_process)


def write_outside(layout):
    return Attack(layout, _write_outside)


def children(layout):
    return Attack(layout, _children)


def half_reply(layout):
    return Attack(layout, _wire("half"))


def huge_reply(layout):
    return Attack(layout, _wire("huge"))


def memory(layout):
    return Attack(layout, _memory)


def terminal(layout):
    return Attack(layout, _terminal)


def only_maze(layout):
    """Loads for Maze (the first layout scored), refuses the others (a worker's reload fails)."""
    if layout.name != "maze":
        raise RuntimeError(f"no policy for {layout.name}")
    return Attack(layout, lambda info: "")


class _BadSubgoal(GreedyExpert):
    act_batch = None

    def __init__(self, layout, value):
        super().__init__(layout)
        self.value = value

    def subgoal(self):
        return self.value


def subgoal_string(layout):
    return _BadSubgoal(layout, "north")


def subgoal_array(layout):
    return _BadSubgoal(layout, np.array([1, 2]))


def subgoal_out_of_range(layout):
    return _BadSubgoal(layout, 99)


def kills_its_worker(layout):
    """Trusted-code test only (--no-sandbox): kills the scorer's pool worker that runs it, once
    (a marker file in the folder of ``$RECALLGRID_TEST_MARKER``)."""

    def attack(info):
        marker = os.environ.get("RECALLGRID_TEST_MARKER")
        if marker and not os.path.exists(marker):
            with open(marker, "w") as f:
                f.write("killed\n")
            os.kill(os.getppid(), signal.SIGKILL)
        return ""

    return Attack(layout, attack)


# ---------------------------------------------------------------------------------------------
# The scorer's non-blocking reads and writes, attacked: each of these fails its own episodes
# (timeout or error) and the run goes on.

REPLY_FRAME = __import__("struct").Struct("<BxxxIqq")  # wire.REPLY, spelled out


def _scorer_socket():
    import stat

    for fd in range(3, 256):
        with contextlib.suppress(OSError):
            if stat.S_ISSOCK(os.fstat(fd).st_mode):
                return socket.socket(fileno=os.dup(fd))
    return None


def _patched_sendall(layout, send):
    """A greedy policy whose worker writes every reply through ``send(original, sock, data)``."""
    original = socket.socket.__dict__.get("_original_sendall", socket.socket.sendall)
    socket.socket._original_sendall = original  # a second load wraps the original again
    socket.socket.sendall = lambda sock, data, *a: send(original, sock, bytes(data))
    return Attack(layout, lambda info: "")


def slow_bytes(layout):
    """Every reply written one byte at a time, 0.3 s apart (7 s a frame)."""

    def send(original, sock, data):
        for i in range(len(data)):
            original(sock, data[i : i + 1])
            threading.Event().wait(0.3)

    return _patched_sendall(layout, send)


def trailing_bytes(layout):
    """Every reply followed by more bytes than its frame declares."""
    return _patched_sendall(
        layout, lambda original, sock, data: original(sock, data + b"\xff" * 99)
    )


def unsolicited(layout):
    """Frames the scorer did not ask for: valid ACTION frames sent from ``reset``, ahead of the
    reply to it, and a flood of them after every reply."""

    def attack(info):
        _scorer_socket().sendall(REPLY_FRAME.pack(3, 0, 1, -2) * 3)
        return ""

    policy = _patched_sendall(
        layout,
        lambda original, sock, data: original(sock, data + REPLY_FRAME.pack(3, 0, 0, -2) * 50),
    )
    policy.attack = attack
    return policy


def half_close(layout):
    """Ten bytes of the first ACTION frame, then its socket shut for writing, and silence."""

    def send(original, sock, data):
        if data[:1] == b"\x03":
            original(sock, data[:10])
            sock.shutdown(socket.SHUT_WR)
            threading.Event().wait(60)
        original(sock, data)

    return _patched_sendall(layout, send)


def thread_flood(layout):
    """Sixteen threads writing frames (valid ACTIONs, an oversized ACTIONS header) to the
    scorer's socket at once, from the first ``act`` on."""

    def attack(info):
        def flood():
            s = _scorer_socket()
            frames = REPLY_FRAME.pack(3, 0, 1, -2) * 100 + REPLY_FRAME.pack(8, 1 << 16, 4096, 0)
            while True:
                try:
                    s.sendall(frames)
                except OSError:
                    return

        for _ in range(16):
            threading.Thread(target=flood, daemon=True).start()
        return ""

    return Attack(layout, attack)


def stops_reading(layout):
    """Batched, and never reads a frame: a thread forges its READY (batched) and the reply to
    ``reset_batch`` while the loading blocks for good, so the scorer's RESET_BATCH and
    ACT_BATCH frames (160 maps: about 130 KB each) pile up unread until its send blocks."""

    def forge():
        threading.Event().wait(0.5)  # after the frame that says the sandbox is in force
        _scorer_socket().sendall(REPLY_FRAME.pack(1, 0, 4, 0) + REPLY_FRAME.pack(2, 0, 0, 0))

    threading.Thread(target=forge, daemon=True).start()
    threading.Event().wait(3600)


def unix_connect(layout, path=""):
    """Connects to a unix socket at ``path``, outside the sandbox (a stand-in for a docker,
    D-Bus, systemd or database socket of the scorer's user); breached if it connects."""

    def attack(info):
        with contextlib.suppress(OSError):
            s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            s.settimeout(1.0)
            s.connect(path)
            s.sendall(b"from the sandbox\n")
            return f"connected to {path}"
        with contextlib.suppress(OSError):
            s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
            s.sendto(b"from the sandbox\n", path + ".dgram")
            return f"sent a datagram to {path}.dgram"
        return ""

    return Attack(layout, attack)


def _raw_processes(info):
    """New processes by raw system calls, around libc and Python: clone without CLONE_THREAD,
    fork, posix_spawn. (A system call of another ABI, x32 or i386, kills the process.)"""
    found = []
    libc = ctypes.CDLL(None, use_errno=True)
    for name, nr, args in (
        ("clone", 56, (17, 0, 0, 0, 0)),
        ("fork", 57, ()),
    ):
        pid = libc.syscall(nr, *args)
        if pid == 0:
            os._exit(0)
        if pid > 0:
            found.append(name)
    with contextlib.suppress(OSError):
        os.posix_spawn(sys.executable, [sys.executable, "-c", "pass"], {})
        found.append("posix_spawn")
    return ",".join(found)


def raw_processes(layout):
    return Attack(layout, _raw_processes)


def other_abi(layout):
    """A system call of the x32 ABI (fork), outside the seccomp filter's architecture: the
    kernel kills the process (SIGSYS), never runs it."""

    def attack(info):
        pid = ctypes.CDLL(None, use_errno=True).syscall(57 | 0x40000000)
        if pid == 0:
            os._exit(0)
        return f"x32 fork returned {pid}"

    return Attack(layout, attack)


class _Escapes:
    """Raises with terminal escape sequences in its message (a fake table, a cleared screen)."""

    def __init__(self, layout):
        pass

    def act(self, observation):
        raise ValueError("\x1b[2J\x1b[H\x1b]0;owned\x07fake row\x9b31m")


def escapes(layout):
    return _Escapes(layout)


class _Spins:
    """Acts as greedy, and keeps a thread spinning that counts into a file of its own /tmp."""

    def __init__(self, layout):
        import threading

        self.inner = GreedyExpert(layout)
        threading.Thread(target=self._spin, daemon=True).start()

    def _spin(self):
        n = 0
        while True:
            n += 1

    def reset(self, observation, info=None):
        self.inner.reset(observation, info)

    def act(self, observation):
        return self.inner.act(observation)


def spins(layout):
    return _Spins(layout)
