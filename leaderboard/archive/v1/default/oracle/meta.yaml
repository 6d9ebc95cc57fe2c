name: privileged oracle
authors: [DexBench maintainers]
policy_type: privileged
description: >-
  The privileged MPPI tracker (dexbench/policies/oracle.py): it reads the simulator and plans on
  its physics, on the suite's first 3 seeds per task (a privileged entry's minimum). Not a
  comparable policy: the upper reference the tasks' solvability is judged against.
