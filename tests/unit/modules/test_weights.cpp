// Named-tensor loading: every problem in one error, nothing copied on failure.
#include <gtest/gtest.h>

#include <set>

#include "phonemenet/core/errors.h"
#include "phonemenet/formats/safetensors.h"
#include "phonemenet/modules/text_encoder.h"
#include "phonemenet/modules/weights.h"
#include "tests/support.h"

namespace phonemenet {
namespace weights_test {

using test::TempDir;

// A small encoder that runs in milliseconds (same layout, smaller sizes).
TextEncoderOptions small_options() {
  return TextEncoderOptions(42).d_model(16).layers(2).heads(2).ffn_dim(32).ffn_kernels({9, 1});
}

// ---------------------------------------------------------------- weights
TEST(Weights, RoundTripCopiesEveryTensor) {
  torch::manual_seed(0);
  TextEncoder a(small_options()), b(small_options());
  load_named_tensors(*b, named_tensors(*a), "a.safetensors");
  for (const auto& p : a->named_parameters())
    EXPECT_TRUE(torch::equal(p.value(), b->named_parameters()[p.key()]));
  EXPECT_TRUE(b->parameters()[0].requires_grad());
}

TEST(Weights, AllProblemsInOneErrorAndNothingCopied) {
  TextEncoder a(small_options()), b(small_options());
  auto tensors = named_tensors(*a);
  const torch::Tensor before = b->named_parameters()["encoder.norm.norm.bias"].clone();
  // drop two keys, add one, break one shape, one dtype
  tensors.erase(tensors.begin());                                       // embedding
  tensors.erase(tensors.begin() + 5);                                   // layer 0 pos_ffn.0.conv.bias
  tensors.emplace_back("decoder.norm.norm.weight", torch::ones({16}));  // unexpected
  for (auto& [name, t] : tensors) {
    if (name == "durPred.linear.w.weight") t = torch::zeros({2, 16});             // wrong shape
    if (name == "encoder.norm.norm.weight") t = torch::ones({16}, torch::kLong);  // wrong kind
    if (name == "encoder.norm.norm.bias") t = t + 1;
  }
  try {
    load_named_tensors(*b, tensors, "enc.safetensors");
    FAIL() << "expected DataError";
  } catch (const DataError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("enc.safetensors: cannot load weights: 2 missing ("), std::string::npos) << m;
    EXPECT_NE(m.find("encPreNet.token_embedding.Embedding.weight [42, 16]"), std::string::npos) << m;
    EXPECT_NE(m.find("encoder.layers.0.pos_ffn.0.conv.bias [32]"), std::string::npos) << m;
    EXPECT_NE(m.find("1 unexpected (decoder.norm.norm.weight [16])"), std::string::npos) << m;
    EXPECT_NE(m.find("1 shape mismatch (durPred.linear.w.weight: file [2, 16] vs module [1, 16])"),
              std::string::npos)
        << m;
    EXPECT_NE(m.find("1 dtype mismatch (encoder.norm.norm.weight: file Long vs module Float)"),
              std::string::npos)
        << m;
  }
  EXPECT_TRUE(torch::equal(before, b->named_parameters()["encoder.norm.norm.bias"]));
  auto dup = named_tensors(*a);
  dup.push_back(dup.front());
  PN_EXPECT_THROW_WITH(load_named_tensors(*b, dup, "d.st"), DataError,
                       "1 duplicate (encPreNet.token_embedding.Embedding.weight)");
}

TEST(Weights, SetRequiresGrad) {
  TextEncoder a(small_options());
  set_requires_grad(*a, false);
  for (const auto& p : a->parameters()) EXPECT_FALSE(p.requires_grad());
}

// Counts by requires_grad, and the tree `model summary` prints: children in registration order,
// each with its own counts, `depth` levels down.
TEST(Weights, ParameterCountsAndModuleTree) {
  struct Net : torch::nn::Module {
    torch::nn::Linear a{nullptr}, b{nullptr};
    Net() {
      a = register_module("a", torch::nn::Linear(3, 4));  // 12 + 4
      b = register_module("b", torch::nn::Linear(4, 2));  // 8 + 2
    }
  };
  Net net;
  set_requires_grad(*net.b, false);
  const ParameterCounts c = parameter_counts(net);
  EXPECT_EQ(c.total, 26);
  EXPECT_EQ(c.trainable, 16);
  EXPECT_EQ(c.frozen(), 10);
  const ModuleNode tree = module_tree("net", net, 1);
  EXPECT_EQ(tree.name, "net");
  ASSERT_EQ(tree.children.size(), 2u);
  EXPECT_EQ(tree.children[0].name, "a");
  EXPECT_EQ(tree.children[0].type, "torch::nn::LinearImpl");
  EXPECT_EQ(tree.children[0].counts.trainable, 16);
  EXPECT_EQ(tree.children[1].counts.frozen(), 10);
  EXPECT_TRUE(tree.children[0].children.empty());
  EXPECT_TRUE(module_tree("net", net, 0).children.empty());
}

}  // namespace weights_test
}  // namespace phonemenet
