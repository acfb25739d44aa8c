#include "geometry/se3_eigen.h"

namespace rdvo::geometry {}  // namespace rdvo::geometry
