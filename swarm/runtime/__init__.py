"""Process plumbing shared by every role: pacing, shutdown, status, supervision."""
