#include <gtest/gtest.h>

#include "scal3r/geometry/lie_group_test_utils.h"

namespace scal3r {
namespace {

TEST(LieGroupContract, SO3d) { testing::ExpectLieGroupContract<SO3d>(1); }
TEST(LieGroupContract, Rigid3d) { testing::ExpectLieGroupContract<Rigid3d>(2); }
TEST(LieGroupContract, Sim3d) { testing::ExpectLieGroupContract<Sim3d>(3); }

}  // namespace
}  // namespace scal3r
