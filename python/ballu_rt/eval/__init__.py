"""Chapter 4's experiments (§4.5–4.6) and their report: the data-driven controller in the simulator under
nominal and changed conditions, beside the pattern generator."""
