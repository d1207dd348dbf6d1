#!/usr/bin/env python3
"""Anonymous resident memory, threads and glibc malloc arenas of PID 1 in
each named container (docs/reliability.md, "Chaos run": the memory a
service gains as its router restarts).

    docs/scripts/container_memory.py CONTAINER...

An arena other than the main one is a 64 MiB reservation: counted here as
an anonymous, inaccessible (---p) mapping larger than 16 MiB.
"""
import subprocess
import sys


def read(container, path):
    out = subprocess.run(["docker", "exec", container, "cat", path], capture_output=True, text=True, check=True)
    return out.stdout


def probe(container):
    status = dict(line.split(":", 1) for line in read(container, "/proc/1/status").splitlines() if ":" in line)
    arenas = 0
    for line in read(container, "/proc/1/maps").splitlines():
        fields = line.split()
        if len(fields) == 5 and fields[1] == "---p":
            start, end = (int(x, 16) for x in fields[0].split("-"))
            arenas += end - start > 16 << 20
    return f"RssAnon={status['RssAnon'].strip()} Threads={status['Threads'].strip()} arenas={arenas}"


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    for name in sys.argv[1:]:
        print(name, probe(name))
