name: follow baseline
authors: [DexBench maintainers]
policy_type: privileged
description: Open-loop replay adapted to where the object starts (reads the start draw from the simulator; no feedback).
