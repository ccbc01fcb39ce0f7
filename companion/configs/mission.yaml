# The default search mission (companion.mission.config.mission_config.MissionConfig): the paper's 30 x 30 search
# at the agile lattice's length scale (cells of 10/3 m, a 100 m x 100 m area) flown at 30 m.
# Check a mission without flying:   companion validate companion/configs/mission.yaml
# Fly it:   companion run --connection udpin:0.0.0.0:14540 --config companion/configs/mission.yaml
# Relative paths are taken from this file's folder. Unknown keys are errors naming the key.
vehicle_id: uav1                 # detections come from uav/<vehicle_id>/detections
area:
  origin_ne_m: [-10.0, -10.0]    # south-west corner of the area, (north, east) m from home
  size_cells: [30, 30]           # (rows along north, cols along east)
  cell_m: 3.3333333333333335     # cell edge, m (the agile lattice = the paper's at 10/3 the scale)
altitude_m: 30.0                 # search altitude above home, m
prior:
  uniform: 0.3                   # or  world: FILE.npz (a companion world file: its prior and no-fly
                                 # cells)  or  map: FILE.npy (float (rows, cols) in (0, 1))
lattice: agile                   # shipped library (primitives/data/agile.json) or a lattice file path
planner:
  name: ours-lstm                # the shipped recurrent policy (policies/ours-lstm); `learned` with
                                 # params {policy: DIR} flies another exported policy; baselines
                                 # (companion.planners.registry): greedy, dp, cmaes, coverage, ...
                                 # A mission file without a planner section flies greedy.
  params: {}                     # the planner's parameters (companion/configs/planners.yaml keys)
  isolate: true                  # run it in its own process: its work never delays the setpoint stream
sensor:                          # the camera model (companion/configs/sensor.yaml keys; omitted = defaults):
  ref_altitude_m: 30.0           # the paper's camera at the agile scale: at 30 m over 10/3 m cells a
  ref_half_width_m: 7.5          # 5 x 5 footprint with error 0.01 + 0.1 per cell of Chebyshev distance
  error_per_m_from_centre: 0.03  # (0.01 / 0.11 / 0.21); the SITL camera must use the same model
energy:
  budget_j: 120000.0             # energy the mission may use from arming, J
  reserve_j: 15000.0             # must remain on the ground, after the landing, J
  return_speed_m_s: 4.0          # straight return (and transit) cruise speed, m/s
  return_accel_m_s2: 2.0         # ... and acceleration, m/s^2
  return_margin: 1.2             # factor on the predicted return energy (flight home + landing)
  land_fast_speed_m_s: 1.5       # the autopilot's landing descent above land_slow_alt_m, m/s
  land_speed_m_s: 0.7            # ... and below it, m/s (PX4 MPC_LAND_SPEED, ArduPilot LAND_SPEED)
  land_slow_alt_m: 5.0           # ... where it slows down, m (PX4 MPC_LAND_ALT2, ArduPilot LAND_ALT_LOW)
  land_hover_s: 5.0              # hover priced into the landing (settling over home, motors on the ground), s
  wind_margin_m_s: 2.0           # headwind priced into the return and landing (drag at this more airspeed), m/s
  battery_critical_pct: 10.0     # at or below: abort, land where the vehicle is
  power: {hover_w: 200.0, accel_w_per_m_s2: 20.0, drag_w_per_m3_s3: 0.5}   # companion.core.energy.PowerModel
zenoh:
  listen: [tcp/127.0.0.1:7447]   # peer mode, scouting off: the camera connects here
  connect: []
  detections_key: ""             # "" = uav/<vehicle_id>/detections
  status_key: ""                 # "" = uav/<vehicle_id>/mission/status
  status_rate_hz: 2.0            # live status messages per vehicle second
  # tls:                         # mutual TLS + default-deny ACL (README "Zenoh security"); every endpoint
  #   ca_certificate: keys/ca.pem  # must then be tls/. Files from: companion keys init keys --vehicle-id uav1
  #   certificate: keys/daemon.pem
  #   private_key: keys/daemon-key.pem
  # camera_common_names: [uav1-camera]  # certificate CNs that may put detections (default <vehicle_id>-camera)
  # ground_common_names: [uav1-ground]  # CNs that may subscribe to the status (default <vehicle_id>-ground)
stream:
  rate_hz: 50.0                  # setpoints per vehicle second
  yaw: constant                  # or velocity (along the horizontal velocity)
  yaw_deg: 0.0
  geofence_margin_m: 5.0         # setpoints are clamped to the area (and home) grown by this
  planning_lead_s: 1.5           # plan the next primitive this long before the current one ends
  realtime_priority: 0           # 1-99: SCHED_RR for the daemon (needs CAP_SYS_NICE); 0 = normal
detections:
  max_age_s: 5.0                 # older frames are stale (vehicle s)
  max_future_s: 0.5              # frames stamped further ahead are future-dated (vehicle s)
  queue_size: 256                # frames waiting for the loop before drops are counted
  camera_ids: [down0]            # only these camera ids are fused (the payload's label; the ACL decides
                                 # who may publish at all)
search:
  max_decisions: 0               # 0 = no limit: the search ends when the budget says return
  max_time_s: 0.0                # 0 = no limit (vehicle s of search)
  found_threshold: 0.95          # belief at which a cell counts as a found target
  seed: 0                        # the planner's seed
geofence:                        # the autopilot's own fence, uploaded before takeoff (mission protocol)
  enabled: true                  # inclusion: the area grown by margin_m, and home; exclusions: no-fly cells
  margin_m: 15.0                 # m beyond the area (more than stream.geofence_margin_m)
  action: hold                   # on a breach: hold, return, land or warn (PX4 GF_ACTION, ArduPilot FENCE_ACTION)
mavlink:
  system_id: 245                 # the companion's own MAVLink ids, 1..255 (a ground station is usually 255)
  component_id: 191              # MAV_COMP_ID_ONBOARD_COMPUTER
timeouts:
  discovery_s: 30.0              # wait for the vehicle's first heartbeat (wall s)
  heartbeat_s: 3.0               # heartbeat silence that counts as link loss (wall s)
  takeoff_s: 90.0                # vehicle s
  land_s: 180.0                  # vehicle s
  link_lost_give_up_s: 300.0     # wall s
  shutdown_grace_s: 5.0          # wall s
log_dir: runs/mission            # output folder (relative to the current folder): mission.jsonl, flight.tlog,
                                 # detections.rec, checkpoint.npz, report.json, report.png
checkpoint_interval_s: 10.0      # vehicle s between atomic checkpoints
