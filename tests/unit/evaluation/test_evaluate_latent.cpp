// `evaluate --latent`: the PhonemeNet runs' latent is recorded in results.json and table.md.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <string>

#include "evaluation/evaluator.h"

namespace phonemenet {
namespace test_evaluate_latent_detail {

TEST(EvaluateLatent, RecordedInResultsJsonAndTable) {
  EvaluationResult r;
  r.corpus = "corpus";
  EXPECT_EQ(results_json(r)["protocol"]["latent"], "posterior");  // the default, as before the option
  EXPECT_NE(results_table_markdown(r).find("PhonemeNet runs' latent: posterior."), std::string::npos);
  r.latent = "mean";
  EXPECT_EQ(results_json(r)["protocol"]["latent"], "mean");
  const std::string table = results_table_markdown(r);
  EXPECT_NE(table.find("PhonemeNet runs' latent: mean."), std::string::npos) << table;
  EXPECT_EQ(EvaluateOptions().latent, "posterior");
}

}  // namespace test_evaluate_latent_detail
}  // namespace phonemenet
