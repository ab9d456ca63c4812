"""AttT2M: text-driven 3D human motion generation (ICCV 2023), reimplemented.

Stage 1: BPST VQ-VAE (`attt2m.models.bpst`, `attt2m.models.vqvae`); stage 2: GLA generator (`attt2m.models.gla`).
Motion format: HumanML3D 263-dim features (`attt2m.motion.features`), skeleton facts in `attt2m.motion.skeleton`.
"""
__version__ = "0.1.0"
