#!/usr/bin/env python3
"""Every configuration key that the code accepts is in docs/configuration.md.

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
    if len(keys) < 100:
        print("FAIL: fewer than 100 keys found: has the parsers' form changed?")
        return 1
    return 1 if missing else 0


if __name__ == "__main__":
    sys.exit(main())
