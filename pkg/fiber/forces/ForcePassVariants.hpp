// yade-fiber: the test seam of the force pass. The equivalence tests (and timings) that compare
// the ways a pass can run include this header to choose one; the scene's interface offers no
// such switch, since every way gives the same bits.
#pragma once

#include "core/FiberNetwork.hpp"
#include "forces/simd/Avx512.hpp"

namespace yadefiber {
namespace variants {

/// How the passes over a half list sum the pairs' forces (HalfListSums; Auto by default).
inline HalfListSums halfListSums(const FiberNetwork& net) { return net.forcePassState().halfListSums; }
inline void setHalfListSums(FiberNetwork& net, HalfListSums h) { net.forcePassState().halfListSums = h; }

/// Which form of the bonded pass runs (BondedPass; Auto by default), and whether the build has
/// the AVX-512 pass that Auto then takes.
inline BondedPass bondedPass(const FiberNetwork& net) { return net.forcePassState().bondedPass; }
inline void setBondedPass(FiberNetwork& net, BondedPass b) { net.forcePassState().bondedPass = b; }
constexpr bool kBondedPassAvx512 =
#if defined(YADEFIBER_FF_AVX512)
    true;
#else
    false;
#endif

}  // namespace variants
}  // namespace yadefiber
