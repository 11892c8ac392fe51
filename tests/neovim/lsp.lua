-- Opens a .lab file in headless Neovim with labflow as its language server, waits for the
-- diagnostics, writes them to the file named by LABFLOW_RESULT (one "line code message" per
-- line, lines one-based), and quits. Written for Neovim 0.7's built-in client.
local labflow = os.getenv("LABFLOW_BIN")
local result = os.getenv("LABFLOW_RESULT")
local file = os.getenv("LABFLOW_FILE")

vim.cmd("edit " .. vim.fn.fnameescape(file))
vim.bo.filetype = "lab"

local client = vim.lsp.start_client({
  name = "labflow",
  cmd = { labflow, "lsp" },
  root_dir = vim.fn.fnamemodify(file, ":p:h"),
})
if not client then
  vim.fn.writefile({ "error: the client did not start" }, result)
  vim.cmd("qall!")
end
vim.lsp.buf_attach_client(0, client)

local ok = vim.wait(15000, function()
  return #vim.diagnostic.get(0) > 0
end, 50)

local lines = {}
if not ok then
  table.insert(lines, "error: no diagnostics within 15 s")
end
for _, d in ipairs(vim.diagnostic.get(0)) do
  local code = d.code or (d.user_data and d.user_data.lsp and d.user_data.lsp.code) or "?"
  table.insert(lines, string.format("%d %s %s", d.lnum + 1, code, (d.message:gsub("\n.*", ""))))
end
vim.fn.writefile(lines, result)
vim.lsp.stop_client(client)
vim.cmd("qall!")
