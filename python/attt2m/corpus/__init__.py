"""The built-in text-motion corpus (`attt2m corpus build`) and its caption-consistency checks
(`attt2m.corpus.checks.check_motion`)."""
