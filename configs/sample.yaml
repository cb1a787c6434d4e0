# yaml-language-server: $schema=./schema.json
#
# Refit every sample garment to every sample character in every pose.
#
#   refit-pipeline run configs/sample.yaml            # all tasks
#   refit-pipeline run configs/sample.yaml --dry-run  # what would run
#
# Paths are relative to this file. Reference: docs/CONFIG.md.
version: 1

characters:
  # Skinned bodies (UsdSkel): evaluated per frame. The *_baked.usdc stages hold the
  # same points as time samples and work just as well here.
  adult_male:   {stage: ../sample_assets/characters/adult_male.usdc,   prim: /Character/Body}
  adult_female: {stage: ../sample_assets/characters/adult_female.usdc, prim: /Character/Body}
  teen_male:    {stage: ../sample_assets/characters/teen_male.usdc,    prim: /Character/Body}
  teen_female:  {stage: ../sample_assets/characters/teen_female.usdc,  prim: /Character/Body}
  child:        {stage: ../sample_assets/characters/child.usdc,        prim: /Character/Body}
  heavy_adult:  {stage: ../sample_assets/characters/heavy_adult.usdc,  prim: /Character/Body}
  elder:        {stage: ../sample_assets/characters/elder.usdc,        prim: /Character/Body}

garments:
  # tshirt + hoodie are refit together as layers (inner first).
  tshirt:
    stage: ../sample_assets/garments/tshirt.usdc
    prim: /Garment/Tshirt
    source: adult_male
    targets: all
    layer_group: upper
    # weights from the asset's primvar; GeomSubset multipliers can adjust regions, e.g.
    #   tightness: {primvar: "refit:tightness", subset_family: region, subsets: {collar: 1.5}}
    tightness: {primvar: "refit:tightness"}
    seams: {enabled: true, uv: st}
  hoodie:
    stage: ../sample_assets/garments/hoodie.usdc
    prim: /Garment/Hoodie
    source: adult_male
    targets: all
    layer_group: upper
    tightness: {primvar: "refit:tightness"}
  jeans:
    stage: ../sample_assets/garments/jeans.usdc
    prim: /Garment/Jeans
    source: adult_male
    tightness: {primvar: "refit:tightness"}
    # gates for `refit-pipeline validate` (defaults: docs/CONFIG.md#quality); seated
    # (frame 4) refits put up to ~1.8 % of the jeans' vertices inside the target's thighs
    quality: {inside_percent: 2.0}
  skirt:
    stage: ../sample_assets/garments/skirt.usdc
    prim: /Garment/Skirt
    source: adult_female
    tightness: {primvar: "refit:tightness"}
    # skinned (output.skinning) the skirt follows the legs it was transferred from: walking
    # and seated, LBS pulls the hem apart where the modelled skirt drapes across (p95 6-10.5 %
    # of the body height against 0.9 % at most for the other garments; docs/BENCHMARKS.md)
    quality: {skin_agreement_p95_percent: 12.0}
  # low-poly siblings (game and character-creator sized: 1.8k and 750 vertices, edges of
  # 1.9 and 2.9 cm, about the relaxation length): the coarse case (docs/BENCHMARKS.md#looseness-issue-26-first-measurements)
  tshirt_lowpoly:
    stage: ../sample_assets/garments/tshirt_lowpoly.usdc
    prim: /Garment/Tshirt_lowpoly
    source: adult_male
    tightness: {primvar: "refit:tightness"}
  skirt_lowpoly:
    stage: ../sample_assets/garments/skirt_lowpoly.usdc
    prim: /Garment/Skirt_lowpoly
    source: adult_female
    tightness: {primvar: "refit:tightness"}
    quality: {skin_agreement_p95_percent: 12.0}

frames: all

solver:
  mode: full
  max_iterations: 25
  tolerance: 5.0e-4

output:
  directory: ../out/sample
  variant_set: fit
  # bind every refit to its target's UsdSkel skeleton (weights transferred from the body;
  # docs/CONFIG.md#output); bodies without UsdSkel skinning get point caches
  skinning: transfer
