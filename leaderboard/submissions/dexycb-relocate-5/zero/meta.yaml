name: zero baseline
authors: [DexBench maintainers]
policy_type: state
description: All-zero actions (mid-range joint targets); ignores the observation.
