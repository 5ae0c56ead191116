# Unitree sport-API response (unitree_ros2 unitree_api/msg/Response), on /api/sport/response.
ResponseHeader header
string data
int8[] binary
