# server/learner: all NP-REPS maths (no gRPC, no SQLite); the learner library follows.
