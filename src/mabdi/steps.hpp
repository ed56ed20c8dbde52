#pragma once
// The stages of one MABDI frame, each a set of free functions over plain data in a file named after
// it (../shared/MABDI.md):
//   1. expected_depth.hpp  E = render(M, P) with exactly the frame's camera
//   2. classify.hpp        which pixels of D are novel (the thesis) or the four sets (the proposal)
//   3. triangulate.hpp     the novel surface S: the image grid, or sampled vertices with Delaunay
//                          connectivity (triangulate_sampled.hpp, its feature image in
//                          feature_image.hpp)
//   4. map_update.hpp      add S to the map (OpenMesh plus its Embree patches), remove, hide;
//      vertex_update.hpp   the supporting measurements refine the map's vertices (qem)
//   cracks.hpp             a measurement: pixels seen through the map's cracks
// The append-everything baseline uses the grid triangulation with nothing classified.
#include "mabdi/classify.hpp"
#include "mabdi/cracks.hpp"
#include "mabdi/expected_depth.hpp"
#include "mabdi/map_update.hpp"
#include "mabdi/triangulate.hpp"
#include "mabdi/triangulate_sampled.hpp"
#include "mabdi/vertex_update.hpp"

