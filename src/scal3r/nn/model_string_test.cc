#include "scal3r/nn/model_string.h"

#include <cmath>

#include <gtest/gtest.h>

#include "scal3r/nn/cut3r_model.h"
#include "scal3r/util/logging.h"

namespace scal3r {
namespace nn {
namespace {

TEST(ModelString, ParsesPythonCallSyntax) {
  const PyValue v = ParsePyExpression(
      "Outer(Inner(a=1, b=-2.5e-1, s='x(y)', t=(512, 512), one=(3,), m=('exp', -inf, inf), "
      "flag=True, none=None, lst=[1, 2], name=torch.float32), 7)");
  ASSERT_EQ(v.kind, PyValue::Kind::kCall);
  EXPECT_EQ(v.text, "Outer");
  ASSERT_EQ(v.items.size(), 2u);
  EXPECT_EQ(v.items[1].int_value, 7);
  const PyValue& inner = v.items[0];
  EXPECT_EQ(inner.Kwarg("a")->AsInt("a"), 1);
  EXPECT_EQ(inner.Kwarg("b")->AsDouble("b"), -0.25);
  EXPECT_EQ(inner.Kwarg("s")->AsString("s"), "x(y)");
  EXPECT_EQ(inner.Kwarg("t")->items.size(), 2u);
  EXPECT_EQ(inner.Kwarg("one")->kind, PyValue::Kind::kTuple);
  const PyValue& m = *inner.Kwarg("m");
  EXPECT_TRUE(std::isinf(m.items[1].float_value) && m.items[1].float_value < 0);
  EXPECT_TRUE(std::isinf(m.items[2].float_value) && m.items[2].float_value > 0);
  EXPECT_TRUE(inner.Kwarg("flag")->AsBool("flag"));
  EXPECT_EQ(inner.Kwarg("none")->kind, PyValue::Kind::kNone);
  EXPECT_EQ(inner.Kwarg("lst")->kind, PyValue::Kind::kList);
  EXPECT_EQ(inner.Kwarg("name")->text, "torch.float32");
  EXPECT_EQ(ConstructorKwargs(v).at("a").int_value, 1);
}

TEST(ModelString, RejectsMalformedInput) {
  for (const char* bad : {"A(", "A(b=)", "A(b='x)", "A(1,, 2)", "A(b=1))", "", "A(b=@)"}) {
    EXPECT_THROW(ParsePyExpression(bad), Error) << bad;
  }
}

TEST(Cut3rConfig, ReadsConstructorArguments) {
  const Cut3rConfig c = Cut3rConfig::FromModelString(
      "ARCroco3DStereo(ARCroco3DStereoConfig(state_size=32, pos_embed='RoPE100', rgb_head=True, "
      "pose_head=True, head_type='dpt', output_mode='pts3d+pose+relative_pose', "
      "depth_mode=('exp', -inf, inf), conf_mode=('exp', 1, inf), enc_embed_dim=32, enc_depth=2, "
      "enc_num_heads=2, dec_embed_dim=24, dec_depth=4, dec_num_heads=3, state_dec_num_heads=2, "
      "local_mem_size=16))");
  EXPECT_EQ(c.state_size, 32);
  EXPECT_EQ(c.StateGridWidth(), 6);  // int(sqrt(32)) = 5 is odd -> 6
  EXPECT_EQ(c.enc_embed_dim, 32);
  EXPECT_EQ(c.dec_num_heads, 3);
  EXPECT_EQ(c.state_dec_num_heads, 2);
  EXPECT_TRUE(c.relative_pose);
  EXPECT_EQ(c.head_type, "dpt");
  EXPECT_EQ(c.rope_base, 100.0);
  // Defaults of the reference constructors.
  const Cut3rConfig d = Cut3rConfig::FromModelString("ARCroco3DStereo(ARCroco3DStereoConfig(pos_embed='RoPE100'))");
  EXPECT_EQ(d.state_size, 324);
  EXPECT_EQ(d.enc_embed_dim, 768);
  EXPECT_EQ(d.dec_depth, 8);
  EXPECT_EQ(d.local_mem_size, 256);
  EXPECT_FALSE(d.relative_pose);
  EXPECT_THROW(Cut3rConfig::FromModelString("M(C(pos_embed='cosine'))"), Error);
  EXPECT_THROW(Cut3rConfig::FromModelString("M(C(pos_embed='RoPE100', depth_mode=('linear', 0, 1)))"),
               Error);
  EXPECT_THROW(Cut3rConfig::FromModelString("M(C(pos_embed='RoPE100', head_type='sam'))"), Error);
}

}  // namespace
}  // namespace nn
}  // namespace scal3r
