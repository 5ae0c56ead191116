# Request policy: priority and whether the robot should skip the reply.
int32 priority
bool noreply
