#include "geometry/flow.h"

namespace rdvo::geometry {}  // namespace rdvo::geometry
