// Line-oriented text files of numbers (trajectories, KITTI calibration and
// times, image lists): private to covor_vo. Errors are std::runtime_error
// naming the file and the line.
#pragma once

#include <cstddef>
#include <filesystem>
#include <functional>
#include <stdexcept>
#include <string>
#include <vector>

namespace covor::vo::text {

std::runtime_error fileError(const std::string& path, std::size_t line, const std::string& what);

/// One token as a number: the whole token as strtod takes it, and finite;
/// otherwise an error "not <what>: 'token'" or "<what> that is not finite: 'token'".
double parseNumber(const std::string& path, std::size_t lineno, const std::string& token,
                   const char* what = "a number");

/// The numbers of one line, after an optional "label:" prefix (KITTI calib
/// style): each a whole token that strtod takes, and finite.
std::vector<double> parseNumbers(const std::string& path, std::size_t lineno, std::string line);

bool isBlankOrComment(const std::string& line);

/// What `path` is: file_type::not_found when there is nothing there; throws
/// "<path>: cannot reach it (<why>)" when it cannot be told (a directory on
/// the way that this user may not search).
std::filesystem::file_type fileType(const std::string& path);

/// The entries of a directory; throws naming it when it cannot be read.
std::vector<std::filesystem::path> directoryEntries(const std::string& dir);

/// Calls line(line number, text) for every data line of a text file (blank
/// and '#' lines skipped, a trailing '\r' dropped); stops early when it
/// returns false. Throws when the file cannot be opened.
void forEachLine(const std::string& path, const std::function<bool(std::size_t, const std::string&)>& line);

/// forEachLine, with each line's numbers (parseNumbers; with
/// `commas_are_spaces`, commas separate them too).
void forEachRow(const std::string& path, bool commas_are_spaces,
                const std::function<bool(std::size_t, const std::vector<double>&)>& row);

/// Checks that `t` (of `path`:`lineno`) is finite and later than the last
/// of `times`, and appends it.
void appendIncreasing(std::vector<double>& times, double t, const std::string& path, std::size_t lineno);

}  // namespace covor::vo::text
