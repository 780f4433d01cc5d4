"""The user study (SPEC §5): protocol files, participant flow, counterbalancing, grounding."""
