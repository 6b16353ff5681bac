"""On-policy data aggregation: the networks fly, the optimal control labels the states their flights reach,
and the networks train on those labels too (``lander aggregate``)."""
