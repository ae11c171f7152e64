"""flight_sim: JSBSim multirotors exposed as MAVLink vehicles over UDP. Never imports uavctl."""
