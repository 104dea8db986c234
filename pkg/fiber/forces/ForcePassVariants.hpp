// yade-fiber: the test seam of the force pass. The equivalence tests (and timings) that compare
// the ways a pass can run include this header to choose one; the scene's interface offers no
// such switch, since every way gives the same bits.
#pragma once

#include "core/FiberNetwork.hpp"

namespace yadefiber {
namespace variants {

/// How the passes over a half list sum the pairs' forces (HalfListSums; Auto by default).
inline HalfListSums halfListSums(const FiberNetwork& net) { return net.forcePassState().halfListSums; }
inline void setHalfListSums(FiberNetwork& net, HalfListSums h) { net.forcePassState().halfListSums = h; }

}  // namespace variants
}  // namespace yadefiber
