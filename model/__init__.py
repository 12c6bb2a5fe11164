"""uavmec's one physics model of the paper's NOMA-aided aerial MEC system."""
