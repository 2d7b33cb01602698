#pragma once
/// Data files compiled into the library (symbol tables, viseme tables, sentence lists,
/// region sets): no install paths, no files to find at run time. The list of files is
/// `phonemenet/resources.cmake`; names are paths relative to the repository root,
/// e.g. "phonemenet/text/symbols/speechbrain.txt".
#include <map>
#include <string>
#include <string_view>
#include <vector>

namespace phonemenet {

/// The bytes of an embedded file. Throws DataError naming the resource when absent.
std::string_view resource(const std::string& name);

/// True when `name` is embedded.
bool has_resource(const std::string& name);

/// All embedded names, sorted.
std::vector<std::string> resource_names();

namespace detail {
const std::map<std::string, std::string_view>& resource_table();  // generated
}

}  // namespace phonemenet
