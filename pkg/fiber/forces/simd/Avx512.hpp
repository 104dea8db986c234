// yade-fiber: whether the force pass has its AVX-512 forms (the Hertz pass's data movement,
// the lane type of the laws and the fused bonded pass). They need AVX-512 F and VL; without,
// the portable loops run, with the same forces.
#pragma once

#if defined(__AVX512F__) && defined(__AVX512VL__)
#define YADEFIBER_FF_AVX512 1
#endif
