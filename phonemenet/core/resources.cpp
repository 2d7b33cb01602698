#include "phonemenet/core/resources.h"

#include "phonemenet/core/errors.h"

namespace phonemenet {

std::string_view resource(const std::string& name) {
  const auto& table = detail::resource_table();
  auto it = table.find(name);
  if (it == table.end()) {
    throw DataError("embedded resource " + quote(name) +
                    " does not exist (add it to phonemenet/resources.cmake)");
  }
  return it->second;
}

bool has_resource(const std::string& name) {
  return detail::resource_table().count(name) > 0;
}

std::vector<std::string> resource_names() {
  std::vector<std::string> names;
  for (const auto& kv : detail::resource_table()) names.push_back(kv.first);
  return names;
}

}  // namespace phonemenet
