"""The ground side of one vehicle's link: one small client per MAVLink micro-service, each registering
its own handlers, as the agent's services do from the other end (sitl/mavlink). gcs.vehicle_link's
VehicleLink composes them.

    client.py            LinkClient, the base; Registry: which handlers each message type goes to
    template.py          where a new client starts
    telemetry_client.py  HEARTBEAT, LOCAL_POSITION_NED, ATTITUDE, SYS_STATUS -> the fleet table's row
    command_client.py    COMMAND_LONG resent until acked; SET_MESSAGE_INTERVAL, REQUEST_MESSAGE
    param_client.py      PARAM_REQUEST_READ resent until answered
    mission_client.py    a mission upload, and the progress the vehicle reports
    origin_finder.py     the vehicle's LOCAL_NED origin: GPS_GLOBAL_ORIGIN, HOME_POSITION or its fix
"""
