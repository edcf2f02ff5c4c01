"""``lpaf-record``: multiview scripted-expert recording into a LeRobotDataset (CLI: :mod:`.cli`)."""
