"""The "On ArduPilot" section of docs/board-contract.md: what real ArduCopter does differently from the plant.

Each point was found by running benchtool against ArduCopter SITL (V4.5.0-dev, ../shared/ardupilot-sitl) on
the plant's physics (`benchtool plant --firmware sitl`); tests/sitl checks the ones a test can hold.
"""

ON_ARDUPILOT = """\
## On ArduPilot

What stock ArduCopter (checked against its SITL build, V4.5.0-dev, with benchtool's on-board Lua script:
`benchtool plant --firmware sitl`, docs/sitl.md) does differently from the replay plant, and what the
tools do about it. The firmware is the truth; where the plant differs, it says so here.

**Motor test (MAV_CMD_DO_MOTOR_TEST).**
- ArduCopter ignores p6: p1 is always the motor's *test order* (`output_test_seq` spins the motor whose
  `add_motor` testing order matches; quad X: A-D = outputs 1, 4, 2, 3), so `calibrate --motor 2` spins
  output 4. The plant numbers its motor test the same way for its `FRAME_CLASS`/`FRAME_TYPE` (it numbered
  by output before), and benchtool's host sends p6 = 1 (MOTOR_TEST_ORDER_SEQUENCE, the order it means) and
  reads the frame to know which output to watch. On a quad X, give calibrate the test-order number of the
  motor on the thrust stand (output 1 = 1 (A), output 2 = 3 (C), output 3 = 4 (D), output 4 = 2 (B)).
- One motor at a time: each command replaces the motor under test, and ArduCopter writes only that
  motor, so a burst of per-motor "PWM = minimum" commands can leave the running motor where it was (the
  plant does the same). A pulse outside 800-2200 us ends the test at once with every output at minimum
  (the plant agrees): `stop_motors` ends with such a command.
- DISARM is ACCEPTED during a motor test but does not end it (the test arms the outputs, not the
  vehicle); the test runs to its timeout. The host's stop is the out-of-range pulse above.
- A motor test while armed (and landed) is ACCEPTED and runs, and its end (`motor_test_stop`) disarms the
  motor layer only (`motors->armed(false)`), never the arming state: the heartbeat then says disarmed, a
  DISARM is ACCEPTED and does nothing (`AP_Arming_Copter::disarm` returns when the motors are not armed),
  and a script that reads `arming:is_armed()` drives on, until a new motor test arms the motor layer and a
  disarm takes. Seen on SITL when the host's stop ended a test before its disarm (5 s of board time). The
  plant does the same (it refused such a test before); `stop_motors` sends its disarm first (and one
  amid its own motor tests, which take a board another station left so back to a disarm that works),
  calibrate refuses an armed board, the script stops on the motors' spool state (SHUT_DOWN) and `step`
  ends its run on the heartbeat's disarm. A motor number
  beyond the frame (5 on a quad) is ACCEPTED and drives nothing until its timeout (so does the plant;
  calibrate reads the frame and stops first).
- The count/pause semantics (p5 > 1: half the timeout at minimum, then the next motor in test order) and
  the percent type (MOT_PWM_MIN + value % of the range) match the plant. The test disables the GCS failsafe
  while it runs, so a lost host is stopped by the test's own timeout: keep `calibrate --motor-timeout` short.

**Parameters.**
- Each parameter has its own type: MOT_PWM_MIN, MOT_PWM_MAX, SR0_EXTRA1, SR0_EXTRA3, ANGLE_MAX,
  SYSID_THISMAV are INT16 (4), BATT_CAPACITY INT32 (6), RC_OVERRIDE_TIME REAL32 (9); every ETC_ parameter
  of the Lua script is REAL32 (a script can only add floats), ETC_RULE and ETC_LOOP_HZ included. The plant
  sends INT32 for the contract's integers. Tools must read values as floats, whatever the type.
- `param_count` is the firmware's (1367; 1399 with the script's table), `param_index` 65535 on reads by
  name. Changes are broadcast on every link (STAT_RUNTIME every 30 s, BARO1_GND_PRESS, ...): match
  PARAM_VALUE by name. ArduPilot paces PARAM_REQUEST_LIST by the link's bandwidth: about 10 s at real time
  over TCP, minutes over a telemetry radio (fetch_all_params gives up only when the list stalls).
- Parameters a script adds do not take values from a `--defaults` file: ETC_ENABLE must be set on the
  board (it is kept in its eeprom).

**Arming and failsafes.**
- ARMING_CHECK 0 is needed on a stand (GPS, EKF position, movement); arming then sends "Warning: Arming
  Checks Disabled". ArduCopter disarms by itself after DISARM_DELAY (10 s) "landed" at zero throttle, which
  a stand always is: the bench file sets 0.
- The GCS failsafe (FS_GCS_ENABLE, FS_GCS_TIMEOUT) counts *board* time since the last HEARTBEAT from
  SYSID_MYGCS (255), and only after a first one was seen; on the ground it disarms. At `--speed` > 1 a host
  heartbeating at 1 Hz of wall time looks lost: the host heartbeats at 1 Hz of board time too.
- HEARTBEAT: base_mode 81 disarmed, 209 armed or in a motor test; system_status 3 STANDBY, 4 ACTIVE,
  5 CRITICAL while a failsafe is active. At boot three heartbeats at time 0, then none for about 2 s of
  board time while the sensors calibrate: the SITL plant says it is ready only after the EKF's tilt
  alignment (8 s of board time).

**Streams and messages.**
- Streams come in ArduPilot's SRn_ groups (EXTRA1: ATTITUDE with AHRS2, SIMSTATE, ...; RC_CHAN:
  SERVO_OUTPUT_RAW, RC_CHANNELS; EXTRA3: SYS_STATUS, BATTERY_STATUS and ten others); SET_MESSAGE_INTERVAL
  works for ATTITUDE_QUATERNION, ATTITUDE_TARGET and SERVO_OUTPUT_RAW, and is DENIED for DEBUG_FLOAT_ARRAY
  ("No ap_message for mavlink id (350)"): the script sends its event message itself, one per sample.
- ATTITUDE_TARGET is ArduCopter's own attitude-controller target (type_mask 0, thrust 0 at idle), not an
  echo of the reference the script tracks: `benchtool report` then takes a tlog's reference from the step
  runner's sidecar (each step from its first send). The board's .bin has neither (ATT.DesRoll is
  ArduCopter's own target too): its report has trigger counts, no step metrics; `--window-from log` opens
  the trigger window at the first sample in both.
- A board time stamp arrives only with stamped messages; the first HEARTBEAT of a connection to a board
  that has been up for minutes comes before any, so the host dates it by the first stamp it sees.

**Links.**
- SITL's TCP serial ports take one client at a time (a second connection waits until the first closes);
  SERIAL2 (TCP 5762 + 10 N) is a second MAVLink port. The firmware starts its main loop only once a client
  has connected to SERIAL0, and listens on every interface (0.0.0.0), not on loopback only.
- Closing a TCP connection with unread input resets it, and the firmware then drops what it had not read
  yet, the host's last motor stops included: the host ends a TCP link with FIN and drains its input first.
  A board that was silent (frozen) when the host gave up can still lose them (it sends first on waking, our
  closed socket answers with a reset): then the motor test's own timeout is the stop.
- A reboot (`firmware install`) re-executes the firmware: time_boot_ms starts again at 0.

**Battery.** SITL's battery monitor reads its own simulated pack (SIM_BATT_VOLTAGE, and a current of 0
with a JSON physics backend): left alone, the board reports the start voltage throughout and 0 A.
SIM_BATT_VOLTAGE takes effect at run time, and a negative BATT_AMP_OFFSET makes the analog monitor
report a current, so the SITL plant writes the physics' pack into both (docs/sitl.md, "The battery the
firmware sees"): the board's SYS_STATUS and BATTERY_STATUS then follow the physics within about 0.1 s of
board time, and current and voltage limits trip as on the plant.
"""
