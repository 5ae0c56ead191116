# Header of a sport-API request: who asks for what, under which lease and policy.
RequestIdentity identity
RequestLease lease
RequestPolicy policy
