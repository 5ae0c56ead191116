# Status of a sport-API response: 0 is success.
int32 code
