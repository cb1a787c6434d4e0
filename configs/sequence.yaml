# yaml-language-server: $schema=./schema.json
#
# The sample animation (issue #27): the characters' four key poses played over 48 frames,
# a skirt and a t-shirt posed through them by their rigs, refit frame by frame onto three
# other characters. Rebuild the assets with sample_assets/generator/build_sequence.py.
#
#   refit-pipeline run configs/sequence.yaml --workers 2      # or: make demo-sequence
#   refit-pipeline report configs/sequence.yaml -o out/sequence_report
#
# Paths are relative to this file. Reference: docs/CONFIG.md.
version: 1

characters:
  # each layer sublayers the character's stage and samples its animation at every frame
  adult_male:   {stage: ../sample_assets/sequences/characters/adult_male.usdc,   prim: /Character/Body}
  adult_female: {stage: ../sample_assets/sequences/characters/adult_female.usdc, prim: /Character/Body}
  teen_female:  {stage: ../sample_assets/sequences/characters/teen_female.usdc,  prim: /Character/Body}
  child:        {stage: ../sample_assets/sequences/characters/child.usdc,        prim: /Character/Body}
  heavy_adult:  {stage: ../sample_assets/sequences/characters/heavy_adult.usdc,  prim: /Character/Body}

garments:
  skirt:
    stage: ../sample_assets/sequences/garments/skirt.usdc
    prim: /Garment/Skirt
    source: adult_female
    targets: [child, heavy_adult, teen_female]
    tightness: {primvar: "refit:tightness"}
  tshirt_lowpoly:
    stage: ../sample_assets/sequences/garments/tshirt_lowpoly.usdc
    prim: /Garment/Tshirt_lowpoly
    source: adult_male
    targets: [child, heavy_adult, teen_female]
    tightness: {primvar: "refit:tightness"}

frames: all

solver:
  mode: full
  # an animation: every frame binds the garment where its first frame binds (no part
  # changes between frames, so no pops); a library of distinct poses keeps per_pose
  binding: first_pose

output:
  directory: ../out/sequence
  variant_set: fit
