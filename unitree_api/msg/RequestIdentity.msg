# Request identity: a caller-chosen request id and the API id (1008 Move, 1003 StopMove, ...).
int64 id
int64 api_id
