"""quadswarm.gcs: the ground-station formation service (`quadswarm gcs`, `demo`, `plot`).

It knows vehicles only through MAVLink, so it flies any autopilot with an ArduCopter
personality, not only quadswarm's agents; it never imports `sitl` (an import-linter contract in
pyproject.toml). Its stand-in vehicles for tests are `quadswarm.testing.FakeFleet`. The service is a
pipeline of stages on sim time (service.py wires them; its docstring draws the loop):

    hub           UDP sockets and parsers; routes messages to each vehicle's link; GCS heartbeat
    vehicle_link  VehicleLink: one vehicle, its setpoints, and the micro-services it speaks (link/)
    link/         one client per micro-service: telemetry, commands, parameters, mission, origin; template
    sim_clock     SimClock: the swarm's sim time from the vehicles' time_boot_ms
    frame_map     FrameMap: a vehicle's LOCAL_NED placed in the swarm NED frame
    fleet         FleetSnapshot: what the links know, frozen once per pass (liveness decided here)
    bringup       per vehicle: healthy position -> GUIDED -> arm -> TAKEOFF -> ready; lost / back
    membership    who follows and who leads (SwarmState); a lost leader: hold, then promote or land
    slots         ShapeConfig and Formation: the shape, and which follower holds which slot
    plan          the leader plan and its PlanSample; PathPlan along --path (path: the trajectory)
    mission_plan  MissionPlan: the leader flies its own uploaded mission in AUTO
    law           the one interface of a formation law: LawInput -> Targets
    law_*         geometric, approach, potential (reference, measured), avoid; template; law_trim: the
                  hold trim of every steered vehicle (leader too), applied after the chain
    tlog          --tlog: a MAVLink telemetry log of every packet seen and sent
    laws          LawConfig and the chain of laws a run flies (METHODS)
    setpoints     SET_POSITION_TARGET_LOCAL_NED to each vehicle, in its own frame
    fence         the vehicles' geofences (PARAM), and the check that keeps the plan inside them
    observer      what watches each pass; record: the Recorder and the run record (CSV)
    report        tables 6.1 / 6.2, settle and convergence, the on-exit action (tables: their text)
    config        Config (each stage's config) and RunConfig: one run as data
    flags         the command line and --config RUN.toml -> a Config;  choice: a flag's text -> its enum
    demo          the thesis's section 6.4 experiment, from scenarios/thesis-6.4.toml
    plot          the thesis's figures from a --record CSV;  view/: the swarm in a browser, live or replayed
"""
