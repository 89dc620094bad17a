"""quadswarm.gcs: the ground-station formation service (`quadswarm gcs`, `demo`, `plot`).

It knows vehicles only through MAVLink, so it flies any autopilot with an ArduCopter
personality, not only quadswarm's agents; it never imports `sitl`.

    link      UDP MAVLink hub: per-vehicle telemetry, commands, missions, the sim clock
    frames    WGS-84 geodetic <-> tangent-plane NED; each vehicle's LOCAL_NED -> swarm frame
    path      the leader's path: waypoints, dwell, jerk-limited legs, heading
    service   bring-up, the setpoint loop (geometric / potential field + avoidance), tables
    record    the run record and its CSV;  plot: the thesis's figures from it
    tables    tables 6.1 / 6.2, settle and convergence times
    demo      the thesis's section 6.4 experiment with both methods
    fakefleet point-mass MAVLink vehicles for tests and the 100-vehicle benchmark
"""
