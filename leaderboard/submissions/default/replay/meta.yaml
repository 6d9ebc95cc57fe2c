name: replay baseline
authors: [DexBench maintainers]
policy_type: state
description: Open-loop replay of the reference's joint targets (task_info["reference_actions"]).
