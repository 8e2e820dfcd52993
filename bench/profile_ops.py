#!/usr/bin/env python3
"""Sums a libtorch Chrome trace (bench_model --profile FILE) by operator, self time first.

Usage: bench/profile_ops.py trace.json [top_n]
Self time = an event's duration less that of the events nested in it (one thread's trace).
"""
import collections
import json
import sys


def main() -> None:
    events = [e for e in json.load(open(sys.argv[1])) if e.get("ph") == "X"]
    top = int(sys.argv[2]) if len(sys.argv) > 2 else 20
    events.sort(key=lambda e: (e["ts"], -e["dur"]))
    child = collections.defaultdict(float)
    stack = []
    for i, e in enumerate(events):
        while stack and events[stack[-1]]["ts"] + events[stack[-1]]["dur"] <= e["ts"]:
            stack.pop()
        if stack:
            child[stack[-1]] += e["dur"]
        stack.append(i)
    self_us, calls = collections.Counter(), collections.Counter()
    for i, e in enumerate(events):
        self_us[e["name"]] += e["dur"] - child[i]
        calls[e["name"]] += 1
    print(f"total self time {sum(self_us.values()) / 1e6:.2f} s")
    for name, us in self_us.most_common(top):
        print(f"{name:<40} {us / 1e6:8.3f} s {calls[name]:7d} calls")


if __name__ == "__main__":
    main()
