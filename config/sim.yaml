# pher_sim_node parameters: python -m pher_sim_node --ros-args --params-file config/sim.yaml [-p key:=value ...]
# See docs/sim_node.md for the lockstep protocol these control.
/**:
  ros__parameters:
    env_id: FetchPush-v4          # a supported goal env id (an unsupported one fails at start-up, listing them)
    sim_id: ""                    # /pher/<sim_id>; empty derives it from env_id (FetchPush-v4 -> fetch_push_0)
    seed: 0                       # seed of the first reset; later resets continue the env RNG (settable at run time)
    mode: lockstep                # lockstep | free_running
    step_timeout_s: 1.0           # lockstep: seconds without a valid command before the timeout policy acts (0: never)
    timeout_policy: republish     # republish (re-send step k forever) | truncate (after max_timeout_republish)
    max_timeout_republish: 10     # truncate: republishes of one step before the episode is closed as truncated
    first_episode: 0              # id of the first episode (the stack gives a respawned sim a fresh range)
    max_episode_steps: 0          # 0: the env's registered limit (Fetch 50, Hand 100)
    rate_hz: 25.0                 # free_running: steps per second (25 Hz = real time at dt 0.04 s)
    diagnostics_period_s: 1.0     # counters on /diagnostics
    tools_rate_hz: 0.0            # joint_states and clock at most this often (wall time; 0: after every step)
    camera_enabled: false         # offscreen rgb8 images on /pher/<sim_id>/camera/image_raw (MUJOCO_GL=egl default)
    camera_rate_hz: 10.0
    camera_width: 320
    camera_height: 240
