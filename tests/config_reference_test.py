#!/usr/bin/env python3
"""Every configuration key that the code accepts is in docs/configuration.md,
and every key that the reference's tables name is one the code accepts.

config_reference_test.py SOURCE_DIR: reads the keys of each allowOnly({...})
list in the agent's and the replay's configuration parsers and the fusion
keys (graphConfigKeys, solverConfigKeys), and fails naming each key that no
backticked span of the reference holds as a word.
"""
import re
import sys


def main():
    root = sys.argv[1]
    sources = ["agent/src/agent_config.cc", "agent/src/replay_main.cc", "config/src/json_config.cc"]
    keys = {}
    for path in sources:
        text = open(f"{root}/{path}", encoding="utf-8").read()
        lists = [m.group(1) for m in re.finditer(r"allowOnly\(\{(.*?)\}\)", text, re.S)]
        lists += [m.group(1) for m in re.finditer(r"ConfigKeys\(\) \{\s*return \{(.*?)\};", text, re.S)]
        for body in lists:
            for k in re.findall(r'"([A-Za-z0-9_]+)"', body):
                keys.setdefault(k, path)
    doc = open(f"{root}/docs/configuration.md", encoding="utf-8").read()
    words = set()
    for span in re.findall(r"`([^`]+)`", doc):
        words.update(re.findall(r"[A-Za-z0-9_]+", span))
    missing = sorted(k for k in keys if k not in words)
    print(f"{len(keys)} keys in {', '.join(sources)}; {len(keys) - len(missing)} in docs/configuration.md")
    for k in missing:
        print(f"FAIL: key \"{k}\" ({keys[k]}) is not in docs/configuration.md")
    # And the other way: each key a table row of the reference names (its
    # first cell: `a/b`, `c`, with `i` for an array index) is one the code takes.
    listed = set()
    for line in doc.splitlines():
        cells = line.split("|")
        if len(cells) > 2 and line.startswith("|"):
            for span in re.findall(r"`([^`]+)`", cells[1]):
                listed.update(t for t in re.findall(r"[A-Za-z0-9_]+", span) if t != "i")
    stale = sorted(k for k in listed if k not in keys)
    print(f"{len(listed)} keys named in the reference's tables")
    for k in stale:
        print(f"FAIL: docs/configuration.md names \"{k}\", which no parser takes")
    if len(keys) < 100 or len(listed) < 80:
        print("FAIL: fewer keys found than there are: has the parsers' or the reference's form changed?")
        return 1
    return 1 if missing or stale else 0


if __name__ == "__main__":
    sys.exit(main())
