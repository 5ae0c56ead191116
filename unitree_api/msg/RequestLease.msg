# Lease under which the request is made (0: none).
int64 id
