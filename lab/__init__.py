"""A lab network: its certificates, the router and its access control, `biartic lab init`."""
