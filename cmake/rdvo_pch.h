// Precompiled header shared by every rdvo target that uses LibTorch (see CMakeLists.txt).
#pragma once
#include <torch/torch.h>
#include <algorithm>
#include <memory>
#include <string>
#include <vector>
