#include "geometry/warp.h"

namespace rdvo::geometry {}  // namespace rdvo::geometry
