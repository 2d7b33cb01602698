// A downstream program built against the installed package.
#include <cstdio>

#include "phonemenet/core/config.h"
#include "phonemenet/formats/arkit.h"

int main() {
  auto src = phonemenet::load_config_string("a: 3\n", "inline");
  phonemenet::ConfigReader r(src);
  int a = r.required<int>("a");
  std::printf("downstream ok %d %s\n", a, phonemenet::arkit_names()[17].c_str());
  return a == 3 ? 0 : 1;
}
