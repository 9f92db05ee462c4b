# proto/reps/v1: the wire contract (filled in by the service work).
