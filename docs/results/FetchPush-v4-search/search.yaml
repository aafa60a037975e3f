env_id: FetchPush-v4
mode: pher
target: 0.9
max_epochs: 40
seeds:
- 0
- 1
common_args:
- --torch-threads
- '1'
candidates:
  default: []
  updates40:
  - --updates-per-cycle
  - '40'
  batch512-updates40:
  - --batch-size
  - '512'
  - --updates-per-cycle
  - '40'
  batch256:
  - --batch-size
  - '256'
  updates10:
  - --updates-per-cycle
  - '10'
