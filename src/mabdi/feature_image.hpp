#pragma once
// The feature image of the sampled triangulation (mabdi/triangulate_sampled.hpp): where more
// vertices are needed. Internals that the triangulation and the tests share.
#include <vector>

#include "core/types.hpp"
#include "mabdi/classify.hpp"
#include "mabdi/depth_units.hpp"
#include "mabdi/triangulate_sampled.hpp"

namespace mabdi::detail {

/// Scratch of one evaluation: D in the run's units (`code`, 0 where unmeasured) and |D * K_S| +
/// |D * K_L| (`lap`) on the tiles that need them, and F at the pixels asked for.
struct FeatureWork {
  std::vector<float> code, lap, F;
};
/// F at the pixels of `where` into fw.F (0 elsewhere), reusing fw's buffers.
void computeFeature(const DepthImage& D, const Intrinsics& K, const PixelMask& where, const SampledParams& p, const DepthUnits& u,
                    FeatureWork& fw);

}  // namespace mabdi::detail
