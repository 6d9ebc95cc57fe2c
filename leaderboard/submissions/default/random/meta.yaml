name: random baseline
authors: [DexBench maintainers]
policy_type: state
description: Uniform random actions, seeded per episode; ignores the observation.
