# Header of a sport-API response: the identity of the request answered and its status.
RequestIdentity identity
ResponseStatus status
