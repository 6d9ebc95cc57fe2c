name: oracle (privileged MPPI tracker)
authors: [DexBench maintainers]
policy_type: privileged
description: Sampling-based MPC on copies of the simulator state (dexbench/policies/oracle.py), default settings, seed 0; a feasibility witness, not a deployable policy.
