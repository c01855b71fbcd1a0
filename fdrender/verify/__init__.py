"""Verification tooling: analytic references, an independent ray caster, the accuracy, paper and stability benches."""
