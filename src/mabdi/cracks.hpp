#pragma once
// A measurement, not a stage: the crack pixels of the map as one frame sees it (results/README.md).
// A crack pixel is a measured pixel whose expected ray passes through the map (no hit, or a hit
// behind D by more than the classification threshold) between two pixels that the map explains,
// on the same surface of D: along a row, a column or a diagonal, within `reach_px` on each side.
#include <cstddef>

#include "core/types.hpp"
#include "mabdi/classify.hpp"
#include "mabdi/depth_units.hpp"

namespace mabdi {

struct CrackParams : ModeThresholds {
  int reach_px = 2;  // a crack is at most 2 reach_px - 1 pixels wide
};

/// The number of crack pixels of D given E (empty E: no map, no crack); `cracks`, if given,
/// receives the mask.
std::size_t countCrackPixels(const DepthImage& D, const DepthImage& E, const Intrinsics& K, const CrackParams& p,
                             PixelMask* cracks = nullptr);

}  // namespace mabdi
