# Unitree sport-API request (unitree_ros2 unitree_api/msg/Request; same fields and order, so
# that it matches the Go2's DDS type unitree_api::msg::dds_::Request_).
# Published on /api/sport/request. For Move (api_id 1008) parameter is the JSON
# {"x": vx, "y": vy, "z": vyaw} (body frame, m/s and rad/s); StopMove is api_id 1003.
RequestHeader header
string parameter
uint8[] binary
